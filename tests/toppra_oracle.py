"""toppra (PyPI) as an independent reference for minimum-time path timing.

toppra derives its own constraint coefficients from an inverse-dynamics function (it
evaluates it at (q, 0, q'), (q, q', q''), (q, 0, 0) per grid point) and solves by
reachability analysis. The inverse dynamics given to it is written here in NumPy from the
paper's eqs. 12-15 (as tests/arm_oracle.py), so toppra shares nothing with
pycontrol.model.dynamics / time_optimal but the path. toppra would take a viscous-friction term
as proportional to sdot^2 instead of sdot, so it gets the rigid-body torque and the
Coulomb friction (its ``fs_coef``) only: compare it with the model without viscous
friction (D = 0).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint
from toppra.constraint import DiscretizationType

from pycontrol.model.dynamics import NominalModel
from pycontrol.model.kinematics import ArmKinematics
from pycontrol.motion.paths import Path


def rigid_body_torque(p: dict, q, qd, qdd) -> np.ndarray:
    """M(q) qdd + velocity terms (2,) [N.m], eqs. 12-15 without friction (paper's a, b)."""
    m1, m2, l1, l2, lg1, lg2 = (p[k] for k in ("m1", "m2", "l1", "l2", "lg1", "lg2"))
    own1 = (p["k1"] ** 2 * p["JM1"] + m1 * lg1 ** 2 + m2 * (l1 ** 2 + lg2 ** 2)
            + m1 * l1 ** 2 / 3 + m2 * l2 ** 2 / 3)
    own2 = p["k2"] ** 2 * p["JM2"] + m2 * lg2 ** 2 + m2 * l2 ** 2 / 3
    a, b = m2 * l1 * lg2, m2 * lg2 ** 2 + m2 * l2 ** 2 / 3
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    return np.array([(own1 + 2 * a * c2) * qdd[0] + (b + a * c2) * qdd[1]
                     - 2 * a * qd[0] * qd[1] * s2 - a * qd[1] ** 2 * s2,
                     (b + a * c2) * qdd[0] + own2 * qdd[1] + a * qd[0] ** 2 * s2])


class JointPath(toppra.interpolator.AbstractGeometricPath):
    """A pycontrol path seen in joint space, ``q(s)`` with exact ``q'``, ``q''``."""

    def __init__(self, path: Path, kinematics: ArmKinematics):
        self.path, self.kinematics = path, kinematics

    def __call__(self, s, order=0):
        scalar = np.isscalar(s)
        ps = self.path.evaluate(np.atleast_1d(s))
        out = self.kinematics.joint_derivatives(ps.p, ps.dp, ps.ddp)[order]
        return out[0] if scalar else out

    @property
    def dof(self):
        return 2

    @property
    def path_interval(self):
        return np.array([0.0, self.path.length])


class PathSpeedConstraint(toppra.constraint.LinearConstraint):
    """``sdot <= v_s``: on an arc-length path the tool speed is sdot (eq. 2)."""

    def __init__(self, speed: float):
        super().__init__()
        self.speed = speed

    def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
        xbound = np.column_stack([np.zeros(len(gridpoints)), np.full(len(gridpoints), self.speed ** 2)])
        return None, None, None, None, None, None, xbound


@dataclass
class ToppraResult:
    s: np.ndarray
    b: np.ndarray
    duration: float
    solve_time: float


def solve(path: Path, gridpoints: np.ndarray, *, tau_max, speed: float, model: NominalModel,
          interpolation: bool = True) -> ToppraResult:
    """toppra's minimum-time profile on ``gridpoints`` (rest to rest), timed end to end."""
    start = time.perf_counter()
    params = dict(model.parameters)

    def inv_dyn(q, qd, qdd):
        return rigid_body_torque(params, q, qd, qdd)

    mu = [model.parameters["mu1"], model.parameters["mu2"]]
    tau = np.array([[-tau_max[0], tau_max[0]], [-tau_max[1], tau_max[1]]])
    scheme = DiscretizationType.Interpolation if interpolation else DiscretizationType.Collocation
    constraints = [toppra.constraint.JointTorqueConstraint(inv_dyn, tau, mu, discretization_scheme=scheme),
                   PathSpeedConstraint(speed)]
    algorithm = toppra.algorithm.TOPPRA(constraints, JointPath(path, ArmKinematics.of(model)),
                                        gridpoints=gridpoints, solver_wrapper="seidel")
    _, sd, _, _ = algorithm.compute_parameterization(0.0, 0.0, return_data=True)
    elapsed = time.perf_counter() - start
    if sd is None:
        raise RuntimeError("toppra found no parameterization")
    b = np.asarray(sd) ** 2
    root = np.sqrt(b)
    duration = float(np.sum(2 * np.diff(gridpoints) / (root[:-1] + root[1:])))
    return ToppraResult(s=np.asarray(gridpoints), b=b, duration=duration, solve_time=elapsed)
