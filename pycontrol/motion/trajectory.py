"""Objective trajectories: a geometric path and a time law ``s(t)`` along it.

A :class:`Trajectory` gives at any time the joint angles, velocities and accelerations the
arm must follow, by the chain rule from the path's exact derivatives and the time law's
``s, sdot, sddot`` (never by finite differences)::

    p = path(s)                 v = p' sdot                a = p' sddot + p'' sdot^2
    q = IK(p)                   qd = q' sdot               qdd = q' sddot + q'' sdot^2
    q' = J^-1 p'                q'' = J^-1 (p'' - J'(q, q') q')

Time laws (all return a :class:`Trajectory`):

* :func:`fixed_period`: the paper's circles (eqs. 19, 20), the curve's phase advancing
  uniformly, ``2 pi`` per ``period``; already at speed at ``t = 0``.
* :func:`constant_speed`: the raw objective trajectory, the path at its assigned speed
  from ``t = 0`` (sharp corners taken at full speed, no regard for torque).
* :func:`paper`: the paper's realizable trajectory (section III.2): corner arcs at
  ``v_t = sqrt(A_c,max r)``, straight lines by maximum joint acceleration / assigned speed.
* :func:`optimal`: minimum time along the path (:mod:`pycontrol.motion.time_optimal`).

``paper`` and ``optimal`` honour :class:`~pycontrol.motion.phase_plane.Limits` (torque from the
nominal model, friction included; tool speed; optionally tool acceleration, torque rate and
the torque ripple of a held command), start and end at rest, and are checked by
:func:`limit_usage` on a fine time grid. (The command a servo holds over each period, from a
continuous command along a trajectory, is :mod:`pycontrol.control.hold`'s.)

Units: t [s], s [m], q [rad], p [m]; arrays (N,) and (N, 2).
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field, fields
from pathlib import Path as FilePath

import numpy as np

from pycontrol.model.dynamics import NominalModel
from pycontrol.errors import ContourError
from pycontrol.model.kinematics import ArmKinematics
from pycontrol.motion.paths import Arc, Path, PhasedCurve, SegmentPath, positive
from pycontrol.motion.polylines import RoundedPolyline
from pycontrol.motion.phase_plane import (Limits, LimitError, PathProblem, constant_speed_limit,
                                   max_acceleration_profile)


class TrajectoryError(ContourError):
    """A time law cannot be built (bad period, limits that admit no motion) or evaluated."""


def _times(t) -> np.ndarray:
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if t.ndim != 1 or not np.all(np.isfinite(t)):
        raise TrajectoryError(f"t must be a finite 1-D array of times [s], got shape {t.shape}")
    return t


# --- time laws ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PathMotion:
    """Arc length and its time derivatives at times ``t``: each (N,), [m], [m/s], [m/s^2]."""

    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray


class TimeLaw(ABC):
    """``s(t)`` along a path, with its first two derivatives."""

    #: time [s] the motion lasts; laws define ``s(t)`` outside ``[0, duration]`` too
    duration: float

    @abstractmethod
    def __call__(self, t: np.ndarray) -> PathMotion:
        """s, sdot, sddot at times ``t`` (N,) [s]."""

    @property
    def switch_times(self) -> np.ndarray:
        """Times [s] in ``(0, duration]`` where ``sddot`` (or for a sharp path ``sdot`` along the
        tangent) jumps; none for smooth laws."""
        return np.empty(0)


@dataclass(frozen=True)
class PhaseLaw(TimeLaw):
    """The phase of a :class:`~pycontrol.motion.paths.PhasedCurve` advancing at a constant rate:
    ``phi = 2 pi t / period``; periodic in ``t``, so also defined beyond ``duration``."""

    curve: PhasedCurve
    period: float
    duration: float

    def __call__(self, t):
        t = _times(t)
        omega = 2 * math.pi / self.period
        s, ds, dds = self.curve.arc_length_at_phase(omega * t)
        return PathMotion(s=s, sd=ds * omega, sdd=dds * omega ** 2)


@dataclass(frozen=True)
class ConstantSpeedLaw(TimeLaw):
    """``s = speed t`` for ``0 <= t <= duration``; at rest at the ends outside that span."""

    speed: float
    length: float

    @property
    def duration(self) -> float:
        return self.length / self.speed

    corners: tuple = ()

    @property
    def switch_times(self) -> np.ndarray:
        """The end of the motion and the passing of ``corners`` (arc lengths [m] where the
        path's tangent jumps): the joint velocities jump there."""
        return np.array([*(c / self.speed for c in self.corners), self.duration])

    def __call__(self, t):
        t = _times(t)
        moving = (t >= 0) & (t <= self.duration)
        return PathMotion(s=np.clip(self.speed * t, 0.0, self.length), sd=np.where(moving, self.speed, 0.0),
                          sdd=np.zeros_like(t))


@dataclass(frozen=True)
class PhasePlaneLaw(TimeLaw):
    """A time law from a squared path speed ``b = sdot^2`` on a grid ``s`` (N+1,): constant
    path acceleration ``a_i = (b_{i+1} - b_i) / (2 ds_i)`` on each interval, so ``s(t)`` is
    piecewise quadratic and exact; at rest before ``t = 0`` and after :attr:`duration`.

    Attributes
    ----------
    s : (N+1,) grid [m]; b : (N+1,) [m^2/s^2]
    label : which law made it; solve_time : [s] it took (NaN if not measured)
    """

    s: np.ndarray
    b: np.ndarray
    label: str = ""
    solve_time: float = float("nan")

    def __post_init__(self):
        s, b = np.asarray(self.s, dtype=float), np.asarray(self.b, dtype=float)
        if s.ndim != 1 or b.shape != s.shape or s.size < 2 or np.any(np.diff(s) <= 0):
            raise TrajectoryError("a phase-plane law needs an increasing grid s and b of the same shape")
        if np.any(b < 0) or not np.all(np.isfinite(b)):
            raise TrajectoryError("b = sdot^2 must be finite and >= 0")
        root = np.sqrt(b)
        pair = root[:-1] + root[1:]
        if np.any(pair <= 0):
            i = int(np.flatnonzero(pair <= 0)[0])
            raise TrajectoryError(f"the speed is zero over the whole interval s = [{s[i]:.6g}, "
                                  f"{s[i + 1]:.6g}] m: the path is never traversed")
        object.__setattr__(self, "s", s)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "_nodes", np.concatenate([[0.0], np.cumsum(2 * np.diff(s) / pair)]))

    @property
    def a(self) -> np.ndarray:
        """Path acceleration (N,) [m/s^2] on each interval."""
        return np.diff(self.b) / (2 * np.diff(self.s))

    @property
    def node_times(self) -> np.ndarray:
        """Times (N+1,) [s] at which the grid nodes are passed."""
        return self._nodes.copy()

    @property
    def duration(self) -> float:
        return float(self._nodes[-1])

    @property
    def switch_times(self) -> np.ndarray:
        """Nodes where ``a`` changes, and the end, where the motion stops."""
        a = self.a
        return np.concatenate([self._nodes[1:-1][np.diff(a) != 0], self._nodes[-1:]])

    def __call__(self, t):
        t = _times(t)
        nodes = self._nodes
        k = np.clip(np.searchsorted(nodes, t, side="right") - 1, 0, len(nodes) - 2)
        tau = np.clip(t - nodes[k], 0.0, nodes[k + 1] - nodes[k])
        v0, a = np.sqrt(self.b[k]), self.a[k]
        s = np.minimum(self.s[k] + v0 * tau + a * tau ** 2 / 2, self.s[k + 1])
        sd = np.maximum(v0 + a * tau, 0.0)
        moving = (t >= 0) & (t <= nodes[-1])
        return PathMotion(s=np.where(t < 0, self.s[0], s), sd=np.where(moving, sd, 0.0),
                          sdd=np.where(moving, a, 0.0))


# --- trajectory ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TrajectorySample:
    """A trajectory evaluated at times ``t``.

    Attributes
    ----------
    t : (N,) [s]
    s, sd, sdd : (N,) arc length [m] and its derivatives [m/s], [m/s^2]
    p : (N, 2) [m], the tool point; v (N, 2) [m/s] and a (N, 2) [m/s^2] its velocity and
        acceleration (``None`` below order 1 / 2)
    q, qd, qdd : (N, 2) joint angles [rad], velocities [rad/s], accelerations [rad/s^2]
        (``qd``/``qdd`` ``None`` below order 1 / 2)
    """

    t: np.ndarray
    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray
    p: np.ndarray
    q: np.ndarray
    v: np.ndarray | None = None
    qd: np.ndarray | None = None
    a: np.ndarray | None = None
    qdd: np.ndarray | None = None

    @classmethod
    def concatenate(cls, samples, order=None) -> "TrajectorySample":
        """The samples one after the other, then taken in ``order`` (an index array), if given."""
        samples = list(samples)
        out = {}
        for f in fields(cls):
            parts = [getattr(x, f.name) for x in samples]
            if any(part is None for part in parts):
                out[f.name] = None
            else:
                joined = np.concatenate(parts)
                out[f.name] = joined if order is None else joined[order]
        return cls(**out)

    def to_csv(self, path: str | FilePath) -> FilePath:
        """Write one row per time, SI units in the header; returns the path."""
        path = FilePath(path)
        cols = {"t[s]": self.t, "s[m]": self.s, "sd[m/s]": self.sd, "sdd[m/s2]": self.sdd,
                "x[m]": self.p[:, 0], "y[m]": self.p[:, 1], "q1[rad]": self.q[:, 0], "q2[rad]": self.q[:, 1]}
        for name, arr, unit in (("v", self.v, "m/s"), ("a", self.a, "m/s2")):
            if arr is not None:
                cols |= {f"{name}x[{unit}]": arr[:, 0], f"{name}y[{unit}]": arr[:, 1]}
        for name, arr, unit in (("qd", self.qd, "rad/s"), ("qdd", self.qdd, "rad/s2")):
            if arr is not None:
                cols |= {f"{name}1[{unit}]": arr[:, 0], f"{name}2[{unit}]": arr[:, 1]}
        from pycontrol.plant.table import write_number_csv

        return write_number_csv(path, cols)


@dataclass(frozen=True)
class Trajectory:
    """A path, a time law along it, and the arm that follows it.

    Call it, ``traj(t, order=2)``, for a :class:`TrajectorySample` at any times ``t`` [s];
    :meth:`sample` does so on a uniform grid. Build one with :func:`fixed_period`,
    :func:`constant_speed` or the limit-honouring laws of this module.

    Attributes
    ----------
    path : the geometric path (the reference for the contour error)
    law : the time law ``s(t)``
    kinematics : the arm's kinematics (paper's link lengths by default)
    name : a label for reports and plots
    """

    path: Path
    law: TimeLaw
    kinematics: ArmKinematics = field(default_factory=ArmKinematics)
    name: str = ""
    #: samples kept by :meth:`at_nodes` (not compared, not pickled)
    _kept: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __getstate__(self):
        return {**self.__dict__, "_kept": {}}

    def __post_init__(self):
        points = getattr(self.path, "points", None)
        if points is not None:  # polylines: name the user's own corner points first
            self.kinematics.check_reachable(points, what="path point")
        self.kinematics.check_reachable(self.path.extreme_points(), what="path point")

    @property
    def duration(self) -> float:
        """Duration of the motion [s]."""
        return float(self.law.duration)

    def __call__(self, t, order: int = 2) -> TrajectorySample:
        """Evaluate at times ``t`` (N,) [s]; ``order`` 0, 1 or 2 sets the highest derivative."""
        if order not in (0, 1, 2):
            raise TrajectoryError(f"order = {order!r}: expected 0, 1 or 2")
        t = _times(t)
        m = self.law(t)
        ps = self.path.evaluate(m.s)
        q, dq, ddq = self.kinematics.joint_derivatives(ps.p, ps.dp, ps.ddp)
        sd, sdd = m.sd[:, None], m.sdd[:, None]
        out = dict(t=t, s=m.s, sd=m.sd, sdd=m.sdd, p=ps.p, q=q)
        if order >= 1:
            out |= dict(v=ps.dp * sd, qd=dq * sd)
        if order >= 2:
            out |= dict(a=ps.dp * sdd + ps.ddp * sd ** 2, qdd=dq * sdd + ddq * sd ** 2)
        return TrajectorySample(**out)

    def at_nodes(self, key, time: np.ndarray) -> TrajectorySample:
        """``self(time, order=2)``, computed once per ``key`` for this trajectory and kept
        read-only: quadrature nodes that every controller driven along it shares (``key``
        names them, e.g. ``("hold", dt, nodes, "fine")`` of :func:`pycontrol.control.hold.hold_quadrature`;
        the caller keeps key and times in step)."""
        sample = self._kept.get(key)
        if sample is None:
            sample = self(time, order=2)
            for f in fields(sample):
                value = getattr(sample, f.name)
                if value is not None:
                    value.setflags(write=False)
            self._kept[key] = sample
        return sample

    def grid(self, dt: float) -> np.ndarray:
        """Uniform times ``k dt``, k = 0 .. ceil(duration / dt): the last one at or just past
        :attr:`duration`, so a simulation on this grid sees the whole motion."""
        dt = positive(dt, "dt", TrajectoryError)
        n = math.ceil(self.duration / dt - 1e-9)
        return dt * np.arange(n + 1)

    def sample(self, dt: float, order: int = 2) -> TrajectorySample:
        """The trajectory on :meth:`grid` ``(dt)``."""
        return self(self.grid(dt), order)

    @property
    def initial_state(self) -> dict[str, float]:
        """Joint state at ``t = 0`` as plant FMU start parameters ``q1_0 q2_0 qd1_0 qd2_0``
        [rad, rad/s], so a simulation starts the arm on the trajectory."""
        x = self(np.array([0.0]), order=1)
        return {"q1_0": x.q[0, 0], "q2_0": x.q[0, 1], "qd1_0": x.qd[0, 0], "qd2_0": x.qd[0, 1]}


# --- trivial laws ------------------------------------------------------------------------------------

def fixed_period(curve: PhasedCurve, *, period: float, duration: float | None = None,
                 kinematics: ArmKinematics | None = None) -> Trajectory:
    """The paper's fixed-period law (eqs. 19, 20): the curve's phase advances ``2 pi`` per
    ``period`` [s] from ``t = 0``, e.g. ``x = xc + R cos(2 pi t / period)`` on a circle.

    The motion is at speed from ``t = 0`` (start the plant with
    :attr:`Trajectory.initial_state`); it honours no torque or speed limit by itself.

    Parameters
    ----------
    curve : a :class:`~pycontrol.motion.paths.Circle` or :class:`~pycontrol.motion.paths.TrainingCurve`.
    period : [s] per revolution (the paper: 10 s).
    duration : [s], default one period.
    """
    if not isinstance(curve, PhasedCurve):
        raise TrajectoryError(f"fixed_period needs a closed curve with a phase (Circle, TrainingCurve), "
                              f"not {type(curve).__name__}")
    period = positive(period, "period", TrajectoryError)
    duration = period if duration is None else positive(duration, "duration", TrajectoryError)
    return Trajectory(curve, PhaseLaw(curve, period, duration), kinematics or ArmKinematics(),
                      name="fixed period")


def constant_speed(path: Path, *, speed: float, kinematics: ArmKinematics | None = None) -> Trajectory:
    """The raw objective trajectory: ``s = speed t`` from ``t = 0`` to the end of ``path``
    (at speed from the first instant, sharp corners taken at full speed).

    Parameters
    ----------
    speed : the assigned Cartesian speed v_s [m/s].
    """
    speed = positive(speed, "speed", TrajectoryError)
    corners = tuple(float(c) for c in path.breakpoints[1:-1])
    return Trajectory(path, ConstantSpeedLaw(speed, path.length, corners), kinematics or ArmKinematics(),
                      name="raw")


# --- limit-honouring laws ---------------------------------------------------------------------------

def optimal(path: Path, limits: Limits | None = None, *, model: NominalModel | None = None,
            kinematics: ArmKinematics | None = None, ds: float = 5e-4, angle: float = 0.01,
            objective: str = "lp", reuse: bool = True) -> Trajectory:
    """Minimum-time trajectory along ``path``, rest to rest, within ``limits``.

    The convex time-optimal path-following problem in ``b = sdot^2``
    (:mod:`pycontrol.motion.time_optimal`, CasADi: HiGHS LP, or Ipopt for ``objective="time"``),
    every limit imposed at both ends of every grid interval.

    Parameters
    ----------
    path : a smooth path (no sharp corner): Circle, RoundedPolyline, TrainingCurve ...
    limits : torque, speed and optional limits (default :class:`Limits` ()).
    model : nominal dynamics giving the torque, friction included (default paper's case 1).
    kinematics : default the model's link lengths.
    ds, angle : grid spacing [m] and maximum tangent turn per interval [rad]
        (:func:`pycontrol.motion.phase_plane.path_grid`); the time converges linearly in ds.
    reuse : take a solution of the same problem from the cache (:func:`pycontrol.motion.time_optimal.solve`;
        the law's ``solve_time`` is then the original solve's); False solves afresh.
    """
    from pycontrol.motion.time_optimal import solve

    start = time.perf_counter()
    model = model or NominalModel()
    kinematics = kinematics or ArmKinematics.of(model)
    problem = PathProblem.build(path, limits or Limits(), model=model, kinematics=kinematics,
                                ds=ds, angle=angle)
    solution = solve(problem, objective=objective, reuse=reuse)
    law = PhasePlaneLaw(solution.s, solution.b, label=f"optimal ({solution.solver})",
                        solve_time=solution.solve_time if solution.reused else time.perf_counter() - start)
    return Trajectory(path, law, kinematics, name="optimal")


@dataclass(frozen=True)
class ArcSpeed:
    """Speed of the paper's law on one arc: where, radius [m], v_t [m/s], and the largest
    constant speed the torque limits allow there [m/s]."""

    name: str
    s_start: float
    s_end: float
    radius: float
    speed: float
    feasible_speed: float


def _arcs(path: Path) -> list[tuple[str, float, float, float]]:
    if isinstance(path, RoundedPolyline):
        return [(f"corner {c.index} ({c.vertex[0]:.6g}, {c.vertex[1]:.6g}) m", c.s_start, c.s_end,
                 c.radius) for c in path.corners]
    if isinstance(path, SegmentPath):
        out, start = [], 0.0
        for k, seg in enumerate(path.segments):
            if isinstance(seg, Arc):
                out.append((f"arc {k} (radius {seg.radius:.6g} m)", start, start + seg.length, seg.radius))
            start += seg.length
        return out
    raise LimitError(f"the paper's law times straight lines and circular arcs; "
                     f"{type(path).__name__} has neither")


def paper(path: Path, limits: Limits | None = None, *, a_c_max: float | None = None,
          model: NominalModel | None = None, kinematics: ArmKinematics | None = None,
          ds: float = 5e-4, angle: float = 0.01) -> Trajectory:
    """The paper's realizable trajectory (section III.2), rest to rest, within ``limits``.

    * arcs (the rounded corners, eq. 8, or a circle) at the uniform speed
      ``v_t = sqrt(a_c_max r)`` of eqs. 9-10 (at most v_s);
    * straight lines by the "maximum joint acceleration strategy" forward from the
      segment's start and backward from its end, switching at P1 / P2 to the "assigned
      Cartesian velocity" v_s where it is reached (Fig. 4), joined at the arcs' v_t. The
      maximum joint acceleration is read as the largest path acceleration the joint
      torques allow (one joint at its limit): joints cannot accelerate independently at
      their limits and stay on the line. Where a path starts or ends on an arc (a circle),
      the arc is entered from rest the same way.

    Parameters
    ----------
    a_c_max : maximum Cartesian (centripetal) acceleration on arcs [m/s^2]. Default: the
        path's own (a :class:`RoundedPolyline` built by the a_c_max / v_t_min rule), else
        the largest value (less 1e-5) at which every arc at its v_t stays within the torque
        limits.
        A value some arc cannot honour raises :class:`LimitError` naming the arc.

    Notes
    -----
    The other parameters are :func:`optimal`'s.
    """
    start = time.perf_counter()
    model = model or NominalModel()
    kinematics = kinematics or ArmKinematics.of(model)
    limits = limits or Limits()
    if limits.torque_rate is not None:
        raise LimitError("limits.torque_rate is honoured by the optimal law only; the paper's law has no "
                         "torque-rate strategy")
    problem = PathProblem.build(path, limits, model=model, kinematics=kinematics, ds=ds, angle=angle)
    arcs = [(name, a, b, r, math.sqrt(constant_speed_limit(problem, a, b))) for name, a, b, r in _arcs(path)]
    if a_c_max is None:
        a_c_max = getattr(path, "a_c_max", None)
    if a_c_max is None:
        # 1e-5 below the largest, so the joined profile's margins keep every arc at its v_t
        a_c_max = (1 - 1e-5) * min((v ** 2 / r for *_, r, v in arcs), default=math.inf)
        if a_c_max == 0:
            raise LimitError("the torque limits admit no constant speed on some arc: no motion possible")
    elif not (math.isfinite(a_c_max) and a_c_max > 0):
        raise LimitError(f"a_c_max = {a_c_max!r}: must be finite and > 0 [m/s^2]")
    cap = problem.speed_cap.copy()
    speeds = []
    for name, a, b, r, feasible in arcs:
        v_t = min(math.sqrt(a_c_max * r), limits.speed)
        if v_t > feasible * (1 + 1e-9):
            raise LimitError(f"a_c_max = {a_c_max:.6g} m/s^2 asks v_t = {v_t:.6g} m/s on {name}, radius "
                             f"{r * 1e3:.4g} mm, but the torque limits allow at most {feasible:.6g} m/s "
                             "there")
        on_arc = (problem.s >= a - 1e-12) & (problem.s <= b + 1e-12)
        cap[on_arc] = np.minimum(cap[on_arc], v_t ** 2)
        speeds.append(ArcSpeed(name=name, s_start=a, s_end=b, radius=r, speed=v_t, feasible_speed=feasible))
    b = max_acceleration_profile(problem, cap)
    law = PaperLaw(problem.s, b, label="paper", solve_time=time.perf_counter() - start,
                   a_c_max=float(a_c_max), arcs=tuple(speeds),
                   lines=_switch_points(path, problem.s, b, limits))
    return Trajectory(path, law, kinematics, name="paper")


@dataclass(frozen=True)
class LineTiming:
    """One straight segment of the paper's law (Fig. 4): from ``s_start`` to ``s_end`` [m],
    maximum joint acceleration up to ``p1``, the assigned speed v_s from ``p1`` to ``p2``,
    maximum deceleration after ``p2`` (arc lengths [m]). Where v_s is not reached
    (``reaches_speed`` False) ``p1 = p2`` is where acceleration turns into deceleration."""

    s_start: float
    s_end: float
    p1: float
    p2: float
    reaches_speed: bool


def _switch_points(path: Path, s: np.ndarray, b: np.ndarray, limits: Limits) -> tuple[LineTiming, ...]:
    out, start = [], 0.0
    for seg in getattr(path, "segments", []):
        end = start + seg.length
        if not isinstance(seg, Arc):
            on = (s >= start - 1e-12) & (s <= end + 1e-12)
            cruise = on & (b >= limits.speed ** 2 * (1 - 1e-9))
            if np.any(cruise):
                p1, p2 = float(s[cruise][0]), float(s[cruise][-1])
            else:
                p1 = p2 = float(s[on][np.argmax(b[on])])
            out.append(LineTiming(s_start=start, s_end=end, p1=p1, p2=p2,
                                  reaches_speed=bool(np.any(cruise))))
        start = end
    return tuple(out)


@dataclass(frozen=True)
class PaperLaw(PhasePlaneLaw):
    """:class:`PhasePlaneLaw` of :func:`paper`, with the corner acceleration it used, the
    speed on every arc (:class:`ArcSpeed`) and the switch points of every straight segment
    (:class:`LineTiming`)."""

    a_c_max: float = float("nan")
    arcs: tuple = ()
    lines: tuple = ()


# --- checks ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class LimitUsage:
    """How much of each limit a trajectory uses, on a fine time grid.

    Attributes
    ----------
    torque_ratio : (2,) max |tau_j| / tau_max_j (nominal model, exact Coulomb sign)
    speed_ratio : max |v_ee| / v_s
    acceleration_ratio : max |a_ee| / a_max (NaN without an acceleration limit)
    worst_time : time [s] of the largest torque ratio
    dt : grid spacing used [s]
    """

    torque_ratio: np.ndarray
    speed_ratio: float
    acceleration_ratio: float
    worst_time: float
    dt: float

    @property
    def max_torque_ratio(self) -> float:
        return float(np.max(self.torque_ratio))


def limit_usage(traj: Trajectory, limits: Limits, *, model: NominalModel | None = None,
                dt: float = 1e-4) -> LimitUsage:
    """Evaluate ``traj`` on a grid of spacing ``dt`` plus both sides of every switch time
    (where the torque jumps) and report the largest use of every limit."""
    model = NominalModel(model.parameters) if model is not None else NominalModel()
    grid = traj.grid(dt)
    jumps = traj.law.switch_times
    eps = 1e-9
    t = np.unique(np.concatenate([grid, jumps - eps, jumps + eps]))
    t = t[(t >= 0) & (t <= traj.duration)]
    x = traj(t)
    tau = model.inverse(x.q, x.qd, x.qdd)["torque"]
    ratio = np.abs(tau) / np.array(limits.tau_max)
    k = int(np.argmax(np.max(ratio, axis=1)))
    acc = (float(np.max(np.hypot(*x.a.T)) / limits.acceleration) if limits.acceleration is not None
           else float("nan"))
    speed = float(np.max(np.hypot(*x.v.T)) / limits.speed)
    return LimitUsage(torque_ratio=ratio.max(axis=0), speed_ratio=speed, acceleration_ratio=acc,
                      worst_time=float(t[k]), dt=dt)
