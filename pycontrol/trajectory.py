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

Units: t [s], s [m], q [rad], p [m]; arrays (N,) and (N, 2).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path as FilePath

import numpy as np

from pycontrol.errors import ContourError
from pycontrol.kinematics import ArmKinematics
from pycontrol.paths import Path, PhasedCurve


class TrajectoryError(ContourError):
    """A time law cannot be built (bad period, limits that admit no motion) or evaluated."""


def _positive(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TrajectoryError(f"{name} = {value!r}: expected a number") from None
    if not (math.isfinite(v) and v > 0):
        raise TrajectoryError(f"{name} = {value!r}: must be finite and > 0")
    return v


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
        """Times [s] in ``(0, duration)`` where ``sddot`` jumps (none for smooth laws)."""
        return np.empty(0)


@dataclass(frozen=True)
class PhaseLaw(TimeLaw):
    """The phase of a :class:`~pycontrol.paths.PhasedCurve` advancing at a constant rate:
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

    def __call__(self, t):
        t = _times(t)
        moving = (t >= 0) & (t <= self.duration)
        return PathMotion(s=np.clip(self.speed * t, 0.0, self.length), sd=np.where(moving, self.speed, 0.0),
                          sdd=np.zeros_like(t))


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
        np.savetxt(path, np.column_stack(list(cols.values())), delimiter=",", header=",".join(cols),
                   comments="", fmt="%.17g")
        return path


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

    def grid(self, dt: float) -> np.ndarray:
        """Uniform times ``k dt``, k = 0 .. ceil(duration / dt): the last one at or just past
        :attr:`duration`, so a simulation on this grid sees the whole motion."""
        dt = _positive(dt, "dt")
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
    curve : a :class:`~pycontrol.paths.Circle` or :class:`~pycontrol.paths.TrainingCurve`.
    period : [s] per revolution (the paper: 10 s).
    duration : [s], default one period.
    """
    if not isinstance(curve, PhasedCurve):
        raise TrajectoryError(f"fixed_period needs a closed curve with a phase (Circle, TrainingCurve), "
                              f"not {type(curve).__name__}")
    period = _positive(period, "period")
    duration = period if duration is None else _positive(duration, "duration")
    return Trajectory(curve, PhaseLaw(curve, period, duration), kinematics or ArmKinematics(),
                      name="fixed period")


def constant_speed(path: Path, *, speed: float, kinematics: ArmKinematics | None = None) -> Trajectory:
    """The raw objective trajectory: ``s = speed t`` from ``t = 0`` to the end of ``path``
    (at speed from the first instant, sharp corners taken at full speed).

    Parameters
    ----------
    speed : the assigned Cartesian speed v_s [m/s].
    """
    speed = _positive(speed, "speed")
    return Trajectory(path, ConstantSpeedLaw(speed, path.length), kinematics or ArmKinematics(),
                      name="raw")
