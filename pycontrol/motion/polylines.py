"""Polylines in the arm's plane: the raw objective contour with sharp corners
(:class:`Polyline`) and the same points with every corner replaced by a tangent arc
(:class:`RoundedPolyline`, eq. 8, Fig. 3), from a maximum corner error ``eps_max`` or from
``a_c_max`` and ``v_t_min`` (section III.2.1). Both are chains of the
:class:`~pycontrol.motion.paths.Line` and :class:`~pycontrol.motion.paths.Arc` segments of
:mod:`pycontrol.motion.paths`, parameterized by arc length ``s`` [m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pycontrol.motion.paths import Arc, Line, PathError, SegmentPath, positive


def _polyline_points(points) -> np.ndarray:
    try:
        p = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        raise PathError(f"points = {points!r}: expected an (N, 2) array of (x, y) points [m]") from None
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 2:
        raise PathError(f"points must be an (N, 2) array with N >= 2, got shape {p.shape}")
    for i in np.flatnonzero(~np.all(np.isfinite(p), axis=1)):
        raise PathError(f"point {i} = {tuple(p[i])} is not finite")
    lengths = np.hypot(*np.diff(p, axis=0).T)
    for i in np.flatnonzero(lengths <= 1e-12 * max(1.0, float(np.abs(p).max()))):
        raise PathError(f"points {i} and {i + 1} repeat ({p[i, 0]:.6g}, {p[i, 1]:.6g}) m: "
                        f"zero-length segment {i}-{i + 1}")
    return p


def _turns(p: np.ndarray) -> np.ndarray:
    """Signed turning angle [rad] at each inner point, in (-pi, pi] (> 0: left turn)."""
    d = np.diff(p, axis=0)
    a_in, a_out = d[:-1], d[1:]
    return np.arctan2(a_in[:, 0] * a_out[:, 1] - a_in[:, 1] * a_out[:, 0], np.sum(a_in * a_out, axis=1))


class Polyline(SegmentPath):
    """The raw objective contour: straight segments through ``points`` (N, 2) [m], sharp
    corners (the tangent ``p'`` jumps there, so no finite speed takes them smoothly)."""

    def __init__(self, points):
        self.points = _polyline_points(points)
        super().__init__([Line(a, b) for a, b in zip(self.points[:-1], self.points[1:])])

    def __repr__(self):
        return f"Polyline({self.points.tolist()})"


@dataclass(frozen=True)
class Corner:
    """One rounded corner of a :class:`RoundedPolyline`.

    Attributes
    ----------
    index : which of the polyline's points it rounds
    vertex : (2,) [m], that point
    turn : signed turning angle ``alpha_1 - alpha_2`` of eq. 8 [rad] (> 0: left turn)
    radius : arc radius r [m]
    error : corner error epsilon [m], distance from the vertex to the arc (eq. 8)
    tangent_length : [m], from the vertex back/forward to where the arc meets the segments
    s_start, s_end : arc lengths [m] of the arc's ends along the path
    """

    index: int
    vertex: np.ndarray
    turn: float
    radius: float
    error: float
    tangent_length: float
    s_start: float
    s_end: float


class RoundedPolyline(SegmentPath):
    """A polyline whose every corner is replaced by the tangent arc of eq. 8 (Fig. 3).

    Give exactly one of the paper's two rules (section III.2.1):

    * ``eps_max``: every corner error is ``eps_max``; the radius of each corner follows from
      its turning angle, ``r = eps cos(d/2) / (1 - cos(d/2))``;
    * ``a_c_max`` with ``v_t_min``: every arc has the radius ``r = v_t_min^2 / a_c_max`` that
      a tangential speed ``v_t_min`` needs at centripetal acceleration ``a_c_max`` (eq. 9);
      each corner error follows from eq. 8.

    The path's ends stay where the polyline's are; collinear points need no arc.

    Parameters
    ----------
    points : (N, 2) [m]
    eps_max : maximum corner error [m]
    a_c_max : maximum Cartesian (centripetal) acceleration [m/s^2]
    v_t_min : minimum tangential speed on the arcs [m/s]

    Raises
    ------
    PathError
        naming the cause: repeated points (zero-length segment), a corner that turns
        back on itself, or arcs that need more of a segment than it has.
    """

    def __init__(self, points, *, eps_max: float | None = None, a_c_max: float | None = None,
                 v_t_min: float | None = None):
        self.points = p = _polyline_points(points)
        if (eps_max is None) == (a_c_max is None and v_t_min is None) or (
                eps_max is None and (a_c_max is None or v_t_min is None)):
            raise PathError("give either eps_max, or a_c_max together with v_t_min (eq. 8-9 rules), not "
                            f"eps_max={eps_max!r}, a_c_max={a_c_max!r}, v_t_min={v_t_min!r}")
        self.eps_max = None if eps_max is None else positive(eps_max, "eps_max")
        self.a_c_max = None if a_c_max is None else positive(a_c_max, "a_c_max")
        self.v_t_min = None if v_t_min is None else positive(v_t_min, "v_t_min")
        turns = _turns(p)
        for k in np.flatnonzero(np.abs(turns) > math.pi - 1e-9):
            i = k + 1
            raise PathError(f"corner at point {i} ({p[i, 0]:.6g}, {p[i, 1]:.6g}) m turns back on itself "
                            "(180 deg): no tangent arc can round it")
        half = np.abs(turns) / 2
        c = np.cos(half)
        one_minus_c = 2 * np.sin(half / 2) ** 2  # 1 - cos(half) without cancellation: > 0 for every rounded turn
        rounded = np.abs(turns) > 1e-9
        if self.eps_max is not None:
            radius = np.where(rounded, self.eps_max * c / np.where(rounded, one_minus_c, 1.0), 0.0)
        else:
            radius = np.where(rounded, self.v_t_min ** 2 / self.a_c_max, 0.0)
        error = radius * one_minus_c / c
        tangent = radius * np.tan(half)
        self._check_room(p, tangent)
        segments, corners = [], []
        start = p[0]
        s = 0.0
        for k, turn in enumerate(turns):
            i = k + 1
            d_in = (p[i] - p[i - 1]) / np.hypot(*(p[i] - p[i - 1]))
            d_out = (p[i + 1] - p[i]) / np.hypot(*(p[i + 1] - p[i]))
            if not rounded[k]:
                continue
            a = p[i] - tangent[k] * d_in
            if np.hypot(*(a - start)) > 0:
                segments.append(Line(start, a))
                s += segments[-1].length
            normal = math.copysign(1.0, turn) * np.array([-d_in[1], d_in[0]])
            centre = a + radius[k] * normal
            arc = Arc(centre, float(radius[k]), math.atan2(*(a - centre)[::-1]), float(turn))
            segments.append(arc)
            corners.append(Corner(index=i, vertex=p[i].copy(), turn=float(turn), radius=float(radius[k]),
                                  error=float(error[k]), tangent_length=float(tangent[k]),
                                  s_start=s, s_end=s + arc.length))
            s += arc.length
            start = p[i] + tangent[k] * d_out
        if np.hypot(*(p[-1] - start)) > 0:
            segments.append(Line(start, p[-1]))
        self.corners = corners
        super().__init__(segments)

    def _check_room(self, p: np.ndarray, tangent: np.ndarray) -> None:
        """Each segment must hold the tangent lengths of the arcs at both its ends."""
        need = np.zeros(len(p) - 1)
        need[1:] += tangent   # arc at the segment's start point
        need[:-1] += tangent  # arc at its end point
        have = np.hypot(*np.diff(p, axis=0).T)
        ratio = have / np.where(need > 0, need, np.inf)
        k = int(np.argmin(ratio))
        if ratio[k] >= 1 - 1e-12:
            return
        if self.eps_max is not None:
            rule = (f"corner error eps_max = {self.eps_max * 1e3:.4g} mm; the largest that fits is "
                    f"{self.eps_max * ratio.min() * 1e3:.4g} mm")
        else:
            rule = (f"arc radius v_t_min^2/a_c_max = {self.v_t_min ** 2 / self.a_c_max * 1e3:.4g} mm; "
                    f"the largest v_t_min that fits is {self.v_t_min * math.sqrt(ratio.min()):.4g} m/s")
        raise PathError(f"segment {k}-{k + 1} from ({p[k, 0]:.6g}, {p[k, 1]:.6g}) to ({p[k + 1, 0]:.6g}, "
                        f"{p[k + 1, 1]:.6g}) m is {have[k] * 1e3:.4g} mm long, but its corner arcs need "
                        f"{need[k] * 1e3:.4g} mm of it ({rule})")

    def __repr__(self):
        rule = (f"eps_max={self.eps_max}" if self.eps_max is not None
                else f"a_c_max={self.a_c_max}, v_t_min={self.v_t_min}")
        return f"RoundedPolyline({self.points.tolist()}, {rule})"
