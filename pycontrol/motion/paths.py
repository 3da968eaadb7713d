"""Geometric paths in the arm's plane, parameterized by arc length ``s`` [m].

Every path gives, at any ``s`` in ``[0, length]``, the point ``p(s)`` [m], the unit tangent
``p'(s)`` and the curvature vector ``p''(s)`` [1/m], all exact (closed forms, or for the
training curve an arc length inverted to machine precision), and the distance from any
points to the path (the contour error of a tool point).

* :class:`Circle` (eq. 20) and :class:`TrainingCurve` (eq. 19) are closed curves with a
  native angle (their *phase*), which the paper's fixed-period time law advances uniformly.
* :class:`Line`, :class:`Arc` and their chains, :class:`SegmentPath`, of which
  :mod:`pycontrol.motion.polylines` builds the raw objective contour (``Polyline``: straight
  segments with sharp corners) and its rounding (``RoundedPolyline``: every corner replaced
  by a tangent arc, eq. 8, Fig. 3).

Angles of circles and arcs are measured from the +x axis, counter-clockwise positive.
Arrays: ``s`` (N,), points (N, 2).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from pycontrol.errors import ContourError


class PathError(ContourError):
    """A path cannot be built (degenerate points, corner error too large) or evaluated."""


def _point(value, name: str) -> np.ndarray:
    p = np.asarray(value, dtype=float)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise PathError(f"{name} = {value!r}: expected a finite (x, y) point [m]")
    return p


def positive(value, name: str, error: type[ContourError] = PathError) -> float:
    """``value`` as a float that is finite and > 0, or an ``error`` naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise error(f"{name} = {value!r}: expected a number") from None
    if not (math.isfinite(v) and v > 0):
        raise error(f"{name} = {value!r}: must be finite and > 0")
    return v


def _direction(value: str, name: str = "direction") -> int:
    if value not in ("ccw", "cw"):
        raise PathError(f"{name} = {value!r}: expected 'ccw' (counter-clockwise) or 'cw'")
    return 1 if value == "ccw" else -1


def _unit(angle) -> np.ndarray:
    return np.stack([np.cos(angle), np.sin(angle)], axis=-1)


@dataclass(frozen=True)
class PathSample:
    """A path evaluated at arc lengths ``s``.

    Attributes
    ----------
    s : (N,) [m]
    p : (N, 2) [m], the points
    dp : (N, 2) [-], ``dp/ds``, the unit tangent
    ddp : (N, 2) [1/m], ``d2p/ds2``, the curvature vector (normal, length 1/radius)
    """

    s: np.ndarray
    p: np.ndarray
    dp: np.ndarray
    ddp: np.ndarray


class Path(ABC):
    """A plane curve parameterized by arc length."""

    #: True when the end joins the start (then ``s`` is taken modulo :attr:`length`).
    closed: bool = False

    @property
    @abstractmethod
    def length(self) -> float:
        """Arc length [m]."""

    @property
    @abstractmethod
    def breakpoints(self) -> np.ndarray:
        """Sorted arc lengths [m], from 0 to :attr:`length`, between which the path is
        analytic; ``p''`` (and for :class:`~pycontrol.motion.polylines.Polyline` ``p'``) may jump at the inner ones."""

    @abstractmethod
    def _evaluate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """p, dp, ddp at ``s`` already in ``[0, length]``."""

    @abstractmethod
    def distance(self, points) -> np.ndarray:
        """Distance [m] from each point (N, 2) to the path, shape (N,): the contour error."""

    @abstractmethod
    def extreme_points(self) -> np.ndarray:
        """Points of the path (M, 2) nearest to and farthest from the arm's base (origin),
        with the corners: enough to decide whether the whole path is reachable."""

    def _arc_lengths(self, s) -> np.ndarray:
        s = np.atleast_1d(np.asarray(s, dtype=float))
        if s.ndim != 1 or not np.all(np.isfinite(s)):
            raise PathError(f"s must be a finite 1-D array of arc lengths [m], got shape {s.shape}")
        length = self.length
        if self.closed:
            return np.mod(s, length)
        tol = 1e-12 * max(1.0, length)
        outside = (s < -tol) | (s > length + tol)
        if np.any(outside):
            raise PathError(f"s = {float(s[outside][0])!r} m is outside the path [0, {length:.6g}] m")
        return np.clip(s, 0.0, length)

    def evaluate(self, s) -> PathSample:
        """Point, tangent and curvature vector at arc lengths ``s`` (N,) [m]."""
        s = self._arc_lengths(s)
        p, dp, ddp = self._evaluate(s)
        return PathSample(s=s, p=p, dp=dp, ddp=ddp)

    def __call__(self, s) -> np.ndarray:
        """Points (N, 2) [m] at arc lengths ``s``."""
        return self.evaluate(s).p

    def sample(self, ds: float) -> PathSample:
        """The path on a grid of spacing at most ``ds`` [m] that contains every breakpoint."""
        ds = positive(ds, "ds")
        pieces = [np.linspace(a, b, max(2, math.ceil((b - a) / ds) + 1))
                  for a, b in zip(self.breakpoints[:-1], self.breakpoints[1:])]
        return self.evaluate(np.unique(np.concatenate(pieces)))


# --- primitives ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Line:
    """Straight segment from ``start`` to ``end`` [m]."""

    start: np.ndarray
    end: np.ndarray

    @cached_property
    def length(self) -> float:
        return float(np.hypot(*(self.end - self.start)))

    @cached_property
    def tangent(self) -> np.ndarray:
        return (self.end - self.start) / self.length

    def evaluate(self, sigma: np.ndarray):
        p = self.start + sigma[:, None] * self.tangent
        return p, np.broadcast_to(self.tangent, p.shape).copy(), np.zeros_like(p)

    def distance(self, x: np.ndarray) -> np.ndarray:
        sigma = np.clip((x - self.start) @ self.tangent, 0.0, self.length)
        return np.hypot(*(x - self.start - sigma[:, None] * self.tangent).T)

    def extreme_points(self) -> np.ndarray:
        sigma = np.clip(-self.start @ self.tangent, 0.0, self.length)
        return np.array([self.start, self.end, self.start + sigma * self.tangent])


@dataclass(frozen=True)
class Arc:
    """Circular arc: ``centre`` [m], ``radius`` [m], ``start_angle`` [rad] of the first point
    seen from the centre, signed ``sweep`` [rad] (> 0 counter-clockwise)."""

    centre: np.ndarray
    radius: float
    start_angle: float
    sweep: float

    @property
    def length(self) -> float:
        return self.radius * abs(self.sweep)

    @property
    def sense(self) -> int:
        return 1 if self.sweep > 0 else -1

    def evaluate(self, sigma: np.ndarray):
        angle = self.start_angle + self.sense * sigma / self.radius
        u = _unit(angle)
        p = self.centre + self.radius * u
        dp = self.sense * np.column_stack([-u[:, 1], u[:, 0]])
        return p, dp, -u / self.radius

    def _within(self, angle: np.ndarray) -> np.ndarray:
        """Whether directions ``angle`` (seen from the centre) fall inside the sweep."""
        return np.mod(self.sense * (angle - self.start_angle), 2 * math.pi) <= abs(self.sweep) + 1e-12

    def distance(self, x: np.ndarray) -> np.ndarray:
        d = x - self.centre
        radial = np.abs(np.hypot(d[:, 0], d[:, 1]) - self.radius)
        if abs(self.sweep) >= 2 * math.pi - 1e-12:
            return radial
        ends = self.evaluate(np.array([0.0, self.length]))[0]
        to_ends = np.min(np.hypot(x[:, None, 0] - ends[:, 0], x[:, None, 1] - ends[:, 1]), axis=1)
        return np.where(self._within(np.arctan2(d[:, 1], d[:, 0])), radial, to_ends)

    def extreme_points(self) -> np.ndarray:
        ends = self.evaluate(np.array([0.0, self.length]))[0]
        toward = math.atan2(-self.centre[1], -self.centre[0])  # direction of the base
        angles = np.array([toward, toward + math.pi])
        inside = self.centre + self.radius * _unit(angles[self._within(angles)])
        return np.vstack([ends, inside])


class SegmentPath(Path):
    """A chain of :class:`Line` and :class:`Arc` segments, end to end."""

    def __init__(self, segments: list, *, closed: bool = False):
        if not segments:
            raise PathError("a path needs at least one segment")
        self.segments = list(segments)
        self.closed = closed
        self._starts = np.concatenate([[0.0], np.cumsum([seg.length for seg in self.segments])])

    @property
    def length(self) -> float:
        return float(self._starts[-1])

    @property
    def breakpoints(self) -> np.ndarray:
        return self._starts.copy()

    def _evaluate(self, s):
        index = np.clip(np.searchsorted(self._starts, s, side="right") - 1, 0, len(self.segments) - 1)
        p, dp, ddp = (np.empty((s.size, 2)) for _ in range(3))
        for k in np.unique(index):
            mask = index == k
            p[mask], dp[mask], ddp[mask] = self.segments[k].evaluate(s[mask] - self._starts[k])
        return p, dp, ddp

    def distance(self, points) -> np.ndarray:
        x = np.atleast_2d(np.asarray(points, dtype=float))
        if x.ndim != 2 or x.shape[1] != 2:
            raise PathError(f"points must have shape (N, 2), got {np.shape(points)}")
        return np.min([seg.distance(x) for seg in self.segments], axis=0)

    def extreme_points(self) -> np.ndarray:
        return np.vstack([seg.extreme_points() for seg in self.segments])


# --- closed curves with a phase -----------------------------------------------------------------

class PhasedCurve(Path):
    """A closed curve with a native angle ``phi`` in ``[0, 2 pi)`` (its *phase*, 0 at the
    start), which the paper's fixed-period laws advance uniformly in time."""

    closed = True

    @abstractmethod
    def arc_length_at_phase(self, phi) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``s(phi)`` [m] and its derivatives ``ds/dphi`` [m/rad], ``d2s/dphi2`` [m/rad^2],
        each (N,), for phases ``phi`` (N,) [rad] (any real: the curve repeats every 2 pi,
        ``s`` keeps growing by :attr:`length` per turn)."""


class Circle(SegmentPath, PhasedCurve):
    """Circle (eq. 20): ``p = centre + radius (cos a, sin a)``, ``a = start_angle +- s/radius``.

    Parameters
    ----------
    centre : (x, y) [m]; the paper does not give it, so it is always explicit.
    radius : [m] (the paper's test circle: 0.02).
    direction : ``"ccw"`` (counter-clockwise, eq. 20) or ``"cw"``.
    start_angle : angle [rad] of the start point seen from the centre, from +x (eq. 20: 0).
    """

    def __init__(self, centre, radius: float, *, direction: str = "ccw", start_angle: float = 0.0):
        self.centre = _point(centre, "centre")
        self.radius = positive(radius, "radius")
        self.direction = direction
        self.start_angle = float(start_angle)
        if not math.isfinite(self.start_angle):
            raise PathError(f"start_angle = {start_angle!r}: expected a finite angle [rad]")
        sweep = _direction(direction) * 2 * math.pi
        super().__init__([Arc(self.centre, self.radius, self.start_angle, sweep)], closed=True)

    def arc_length_at_phase(self, phi):
        phi = np.atleast_1d(np.asarray(phi, dtype=float))
        return self.radius * phi, np.full_like(phi, self.radius), np.zeros_like(phi)

    def __repr__(self):
        return (f"Circle(centre={tuple(self.centre)}, radius={self.radius}, "
                f"direction={self.direction!r}, start_angle={self.start_angle})")


class TrainingCurve(PhasedCurve):
    """The paper's training curve (eq. 19), a circle with a harmonic added::

        p(phi) = centre + radius [(cos phi, sin phi) + ratio (cos(h phi), sin(h phi))]

    (``phi`` runs clockwise for ``direction="cw"``). Eq. 19 as printed,
    ``R cos(0.2 pi t) + R cos(0.2 pi t)/5``, has lost the harmonic's argument: with
    ``harmonic=1`` it is literally a circle of radius 1.2 R. The default ``harmonic=3``
    (with the printed ``ratio=1/5``) is our choice: a smooth, cusp-free curve whose speed
    varies 0.4..1.6 and whose curvature spans a wider range than the test circle's, so the
    training data excite the dynamics beyond the test conditions. The curve needs
    ``|harmonic| * ratio < 1`` (else it has cusps, where the speed vanishes).

    Parameters
    ----------
    centre : (x, y) [m]
    radius : R [m] (the paper's: 0.02)
    harmonic : integer h != 0 (negative: the harmonic turns the other way)
    ratio : amplitude of the harmonic relative to R (the paper's 1/5)
    direction : ``"ccw"`` or ``"cw"``
    """

    _PANELS = 256
    _NODES = 10

    def __init__(self, centre, radius: float = 0.02, *, harmonic: int = 3, ratio: float = 0.2,
                 direction: str = "ccw"):
        self.centre = _point(centre, "centre")
        self.radius = positive(radius, "radius")
        if not (isinstance(harmonic, (int, np.integer)) and harmonic != 0):
            raise PathError(f"harmonic = {harmonic!r}: expected a non-zero integer (the curve must close)")
        self.harmonic = int(harmonic)
        self.ratio = float(ratio)
        if not (math.isfinite(self.ratio) and self.ratio >= 0):
            raise PathError(f"ratio = {ratio!r}: must be finite and >= 0")
        if abs(self.harmonic) * self.ratio >= 1:
            raise PathError(f"harmonic * ratio = {self.harmonic * self.ratio:g}: must be < 1 in magnitude, "
                            "else the curve has cusps (zero speed) and no smooth arc-length parameter")
        self.direction = direction
        self.sense = _direction(direction)
        # arc length at panel edges by Gauss-Legendre quadrature (the integrand is analytic)
        self._x, self._w = np.polynomial.legendre.leggauss(self._NODES)
        self._edges = np.linspace(0.0, 2 * math.pi, self._PANELS + 1)
        panel = np.array([self._integrate(a, b) for a, b in zip(self._edges[:-1], self._edges[1:])])
        self._s_edges = np.concatenate([[0.0], np.cumsum(panel)])

    def __repr__(self):
        return (f"TrainingCurve(centre={tuple(self.centre)}, radius={self.radius}, harmonic={self.harmonic}, "
                f"ratio={self.ratio}, direction={self.direction!r})")

    # phase geometry: p(phi) and derivatives with respect to phi
    def _phase_derivatives(self, phi):
        a = self.sense * phi
        h, r, rr = self.harmonic, self.radius, self.radius * self.ratio
        u1, uh = _unit(a), _unit(h * a)
        p = self.centre + r * u1 + rr * uh
        perp = lambda u: np.stack([-u[..., 1], u[..., 0]], axis=-1)  # noqa: E731
        d1 = self.sense * (r * perp(u1) + rr * h * perp(uh))
        d2 = -(r * u1 + rr * h * h * uh)
        return p, d1, d2

    def _speed(self, phi):
        """|dp/dphi| [m/rad], closed form."""
        h, q = self.harmonic, self.ratio
        return self.radius * np.sqrt(1 + (q * h) ** 2 + 2 * q * h * np.cos((h - 1) * phi))

    def _speed_derivative(self, phi):
        h, q = self.harmonic, self.ratio
        return -self.radius ** 2 * q * h * (h - 1) * np.sin((h - 1) * phi) / self._speed(phi)

    def _integrate(self, a, b):
        """Arc length between phases a <= b (arrays), Gauss-Legendre on [a, b]."""
        a, b = np.asarray(a, float), np.asarray(b, float)
        mid, half = (a + b) / 2, (b - a) / 2
        nodes = mid[..., None] + half[..., None] * self._x
        return half * np.sum(self._w * self._speed(nodes), axis=-1)

    @property
    def length(self) -> float:
        return float(self._s_edges[-1])

    @property
    def breakpoints(self) -> np.ndarray:
        return np.array([0.0, self.length])

    def arc_length_at_phase(self, phi):
        phi = np.atleast_1d(np.asarray(phi, dtype=float))
        turns = np.floor(phi / (2 * math.pi))
        local = phi - 2 * math.pi * turns
        k = np.clip(np.searchsorted(self._edges, local, side="right") - 1, 0, self._PANELS - 1)
        s = turns * self.length + self._s_edges[k] + self._integrate(self._edges[k], local)
        return s, self._speed(phi), self._speed_derivative(phi)

    def phase_at(self, s: np.ndarray) -> np.ndarray:
        """Phase [rad] in [0, 2 pi] of arc lengths ``s`` in [0, length], by Newton's method
        from the panels' linear interpolation, each point until its step is at rounding
        level (quadratic convergence: 3 to 5 steps)."""
        s = np.asarray(s, dtype=float)
        phi = np.interp(s, self._s_edges, self._edges)
        active = np.arange(phi.size)
        for _ in range(30):
            s_phi, ds, _ = self.arc_length_at_phase(phi[active])
            step = (s_phi - s[active]) / ds
            phi[active] -= step
            active = active[np.abs(step) > 4 * np.finfo(float).eps * (1.0 + np.abs(phi[active]))]
            if active.size == 0:
                break
        return phi

    def _evaluate(self, s):
        phi = self.phase_at(s)
        p, d1, d2 = self._phase_derivatives(phi)
        speed = self._speed(phi)[:, None]
        dp = d1 / speed
        ddp = (d2 - np.sum(d2 * dp, axis=1, keepdims=True) * dp) / speed ** 2
        return p, dp, ddp

    def _refine(self, phi, objective_grad):
        """Newton iterations on a stationarity condition g(phi) = 0 given g and g'."""
        for _ in range(20):
            g, dg = objective_grad(phi)
            phi = phi - np.where(dg > 0, g / np.where(dg > 0, dg, 1.0), 0.0)
        return phi

    def distance(self, points) -> np.ndarray:
        x = np.atleast_2d(np.asarray(points, dtype=float))
        if x.ndim != 2 or x.shape[1] != 2:
            raise PathError(f"points must have shape (N, 2), got {np.shape(points)}")
        grid = np.linspace(0.0, 2 * math.pi, 2048, endpoint=False)
        pg = self._phase_derivatives(grid)[0]
        nearest = grid[np.argmin(np.sum((x[:, None, :] - pg[None]) ** 2, axis=2), axis=1)]

        def grad(phi):  # d/dphi of |p - x|^2 / 2 and its derivative
            p, d1, d2 = self._phase_derivatives(phi)
            return np.sum((p - x) * d1, axis=1), np.sum(d1 * d1 + (p - x) * d2, axis=1)

        phi = np.clip(self._refine(nearest, grad), nearest - 2 * math.pi / 2048, nearest + 2 * math.pi / 2048)
        return np.hypot(*(self._phase_derivatives(phi)[0] - x).T)

    def extreme_points(self) -> np.ndarray:
        grid = np.linspace(0.0, 2 * math.pi, 2048, endpoint=False)
        r2 = np.sum(self._phase_derivatives(grid)[0] ** 2, axis=1)
        start = grid[[np.argmin(r2), np.argmax(r2)]]

        def grad(phi):  # d/dphi of |p|^2 / 2 and its derivative (sign-flipped at the maximum)
            p, d1, d2 = self._phase_derivatives(phi)
            g, dg = np.sum(p * d1, axis=1), np.sum(d1 * d1 + p * d2, axis=1)
            flip = np.array([1.0, -1.0])
            return flip * g, flip * dg

        return self._phase_derivatives(self._refine(start, grad))[0]
