"""Kinematics of the two-link arm (paper eqs. 7 and 11).

Angles are measured as in the paper (Fig. 1): ``q1`` from the base's +y axis towards +x,
``q2`` of link 2 relative to link 1, so that (eq. 7)::

    x = l1 sin q1 + l2 sin(q1 + q2)
    y = l1 cos q1 + l2 cos(q1 + q2)

Inverse kinematics (eq. 11) takes the branch that inverts eq. 7 with ``0 < q2 < pi``::

    q2 = pi - arccos((l1^2 + l2^2 - r^2) / (2 l1 l2))
    q1 = atan2(x, y) - arccos((l1^2 - l2^2 + r^2) / (2 l1 r)),   r^2 = x^2 + y^2

(the paper prints ``+ arctan(x/y)`` in front of a ``+ arccos``; with this ``q2`` only the
difference reproduces eq. 7, see ``docs/paper-notes.md#inverse-kinematics``).

Units: lengths [m], angles [rad]. Arrays: points ``(N, 2)``, joint vectors ``(N, 2)``,
Jacobians ``(N, 2, 2)``; single points/configurations ``(2,)`` are accepted too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pycontrol.model.dynamics import NominalModel, default_parameters
from pycontrol.errors import ContourError


class KinematicsError(ContourError):
    """A point is out of reach or too close to a singular configuration."""


def _rows(a, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    a2 = np.atleast_2d(a)
    if a2.ndim != 2 or a2.shape[1] != 2:
        raise KinematicsError(f"{name} must have shape (N, 2) or (2,), got {a.shape}")
    return a2


@dataclass(frozen=True)
class ArmKinematics:
    """Forward/inverse kinematics, Jacobian and its derivative of the two-link arm.

    Parameters
    ----------
    l1, l2 : link lengths [m] (the paper's 0.25 and 0.215 by default).
    min_elbow_angle : smallest admissible distance [rad] of ``q2`` from the singular
        configurations ``q2 = 0`` (arm stretched) and ``q2 = pi`` (folded back). Near them
        ``det J = l1 l2 sin q2`` vanishes and a bounded Cartesian speed needs unbounded joint
        speed; 0.05 rad (3 deg) keeps ``|J^-1|`` below about 20/(l1 l2) [1/m].
    """

    l1: float = field(default_factory=lambda: default_parameters()["l1"])
    l2: float = field(default_factory=lambda: default_parameters()["l2"])
    min_elbow_angle: float = 0.05

    def __post_init__(self):
        for name in ("l1", "l2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise KinematicsError(f"{name} = {value!r}: must be a finite length > 0 [m]")
        if not (0 <= self.min_elbow_angle < math.pi / 2):
            raise KinematicsError(f"min_elbow_angle = {self.min_elbow_angle!r}: must be in [0, pi/2) rad")

    @classmethod
    def of(cls, model: NominalModel, **options) -> "ArmKinematics":
        """The kinematics of a nominal model's link lengths."""
        return cls(l1=model.parameters["l1"], l2=model.parameters["l2"], **options)

    # --- radii -------------------------------------------------------------------------------
    @property
    def reach(self) -> tuple[float, float]:
        """(r_min, r_max) [m]: distances from the base that keep ``q2`` at least
        ``min_elbow_angle`` away from pi and from 0."""
        d = self.min_elbow_angle
        r2 = lambda q2: self.l1 ** 2 + self.l2 ** 2 + 2 * self.l1 * self.l2 * math.cos(q2)  # noqa: E731
        return math.sqrt(r2(math.pi - d)), math.sqrt(r2(d))

    def check_reachable(self, points, *, what: str = "point") -> None:
        """Raise :class:`KinematicsError` naming every point out of reach.

        A point is reachable when its distance from the base lies in :attr:`reach`, i.e.
        inside the annulus ``|l1 - l2| < r < l1 + l2`` and far enough from its edges that
        ``min_elbow_angle <= q2 <= pi - min_elbow_angle``.

        Parameters
        ----------
        points : (N, 2) or (2,) [m]
        what : how to call the points in the message (e.g. ``"corner"``).
        """
        p = _rows(points, what)
        if not np.all(np.isfinite(p)):
            bad = [i for i in range(len(p)) if not np.all(np.isfinite(p[i]))]
            raise KinematicsError(f"{what} {bad[0]} = {tuple(p[bad[0]])} is not finite")
        r = np.hypot(p[:, 0], p[:, 1])
        r_min, r_max = self.reach
        problems = []
        for i in np.flatnonzero((r > r_max) | (r < r_min)):
            x, y = p[i]
            if r[i] >= self.l1 + self.l2:
                why = f"beyond l1 + l2 = {self.l1 + self.l2:.4g} m"
            elif r[i] <= abs(self.l1 - self.l2):
                why = f"inside |l1 - l2| = {abs(self.l1 - self.l2):.4g} m"
            elif r[i] > r_max:
                why = (f"within {self.min_elbow_angle:.3g} rad of the stretched-arm singularity q2 = 0 "
                       f"(r_max = {r_max:.4g} m)")
            else:
                why = (f"within {self.min_elbow_angle:.3g} rad of the folded-arm singularity q2 = pi "
                       f"(r_min = {r_min:.4g} m)")
            problems.append(f"{what} ({x:.4g}, {y:.4g}) m is {r[i]:.4g} m from the base, {why}: out of reach")
        if problems:
            raise KinematicsError("; ".join(problems))

    # --- maps --------------------------------------------------------------------------------
    def forward(self, q) -> np.ndarray:
        """Tool point (eq. 7) [m], shape (N, 2) (or (2,) for one configuration)."""
        q_ = _rows(q, "q")
        q1, q12 = q_[:, 0], q_[:, 0] + q_[:, 1]
        p = np.column_stack([self.l1 * np.sin(q1) + self.l2 * np.sin(q12),
                             self.l1 * np.cos(q1) + self.l2 * np.cos(q12)])
        return p[0] if np.ndim(q) == 1 else p

    def inverse(self, points) -> np.ndarray:
        """Joint angles (eq. 11, branch ``0 < q2 < pi``) [rad], shape (N, 2) (or (2,)).

        ``q1 = atan2(x, y) - beta`` lies in ``(-pi - beta, pi - beta]``: it jumps by 2 pi only
        where a path crosses the base's negative y axis (x = 0, y < 0).

        Raises :class:`KinematicsError` naming any point out of reach (:meth:`check_reachable`).
        """
        p = _rows(points, "points")
        self.check_reachable(p)
        x, y = p[:, 0], p[:, 1]
        r2 = x * x + y * y
        q2 = math.pi - np.arccos(np.clip((self.l1 ** 2 + self.l2 ** 2 - r2) / (2 * self.l1 * self.l2), -1, 1))
        beta = np.arccos(np.clip((self.l1 ** 2 - self.l2 ** 2 + r2) / (2 * self.l1 * np.sqrt(r2)), -1, 1))
        q = np.column_stack([np.arctan2(x, y) - beta, q2])
        return q[0] if np.ndim(points) == 1 else q

    def jacobian(self, q) -> np.ndarray:
        """``J = dp/dq`` [m/rad], shape (N, 2, 2) (or (2, 2)); ``J[:, i, j] = d p_i / d q_j``."""
        q_ = _rows(q, "q")
        c1, c12 = np.cos(q_[:, 0]), np.cos(q_[:, 0] + q_[:, 1])
        s1, s12 = np.sin(q_[:, 0]), np.sin(q_[:, 0] + q_[:, 1])
        jac = np.empty((len(q_), 2, 2))
        jac[:, 0, 0] = self.l1 * c1 + self.l2 * c12
        jac[:, 0, 1] = self.l2 * c12
        jac[:, 1, 0] = -self.l1 * s1 - self.l2 * s12
        jac[:, 1, 1] = -self.l2 * s12
        return jac[0] if np.ndim(q) == 1 else jac

    def jacobian_dot(self, q, qd) -> np.ndarray:
        """Time derivative ``dJ/dt`` along joint velocity ``qd`` [m/s/rad], shape (N, 2, 2).

        With ``qd`` replaced by ``dq/ds`` it is ``dJ/ds``, the derivative along a path.
        """
        q_, qd_ = _rows(q, "q"), _rows(qd, "qd")
        w1, w12 = qd_[:, 0], qd_[:, 0] + qd_[:, 1]
        c1, c12 = np.cos(q_[:, 0]), np.cos(q_[:, 0] + q_[:, 1])
        s1, s12 = np.sin(q_[:, 0]), np.sin(q_[:, 0] + q_[:, 1])
        jd = np.empty((len(q_), 2, 2))
        jd[:, 0, 0] = -self.l1 * s1 * w1 - self.l2 * s12 * w12
        jd[:, 0, 1] = -self.l2 * s12 * w12
        jd[:, 1, 0] = -self.l1 * c1 * w1 - self.l2 * c12 * w12
        jd[:, 1, 1] = -self.l2 * c12 * w12
        return jd[0] if np.ndim(q) == 1 else jd

    def joint_derivatives(self, points, dp, ddp) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint angles and their first two derivatives along a Cartesian curve.

        For a curve ``p(s)`` with derivatives ``p'``, ``p''`` (with respect to any parameter:
        time, arc length), returns ``q``, ``q' = J^-1 p'`` and ``q'' = J^-1 (p'' - J' q')``,
        each (N, 2); ``J'`` is :meth:`jacobian_dot` along ``q'``. Exact, no differencing.
        """
        q = self.inverse(points)
        q2 = np.atleast_2d(q)
        jac = self.jacobian(q2)
        dp2, ddp2 = _rows(dp, "dp"), _rows(ddp, "ddp")
        dq = np.linalg.solve(jac, dp2[..., None])[..., 0]
        coriolis = np.einsum("nij,nj->ni", self.jacobian_dot(q2, dq), dq)
        ddq = np.linalg.solve(jac, (ddp2 - coriolis)[..., None])[..., 0]
        if np.ndim(points) == 1:
            return q, dq[0], ddq[0]
        return q, dq, ddq
