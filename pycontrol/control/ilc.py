"""Iterative learning control on the repeated contour: the baseline for pure trial repetition.

Where the networks learn the arm from training motions and then command contours they
never saw, iterative learning control (ILC) repeats the one test motion on the plant and
corrects the command from each trial's error (Bristow, Tharayil & Alleyne, "A survey of
iterative learning control", IEEE Control Systems 26(3), 2006). It needs no model of the
friction or the coupling, only of the servo's linear response, but it learns one motion,
trial by trial, on the arm itself.

Norm-optimal ILC (Amann, Owens & Rogers 1996) with the nominal model: trial k + 1 commands
``u_{k+1} = u_k + du``, with ``du`` minimizing ``|e_k - G du|^2 + weight |du|^2`` per joint,
``e_k`` the joint error at the hold instants and ``G`` the lifted response of the joint's
linear servo loop (paper eq. 3 without the interference and the Coulomb friction)::

    M_jj qdd + (Kv Kt + D) qd + Kp Kv Kt q = Kp Kv Kt u,     u held over each period dt

discretized exactly for the hold (zero-order hold), ``M_jj`` the joint's own inertia.
``G`` is lower-triangular Toeplitz, the product of a banded filter matrix and the
inverse of another; the least-squares problem is solved exactly as a banded system
(see [`update`][pycontrol.control.ilc.update]), ``G`` never formed. Trial 0 commands the
nominal inverse dynamics (held as the scenario's hold rule says), so ILC refines the
model-based feedforward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pycontrol.control.controllers import Command, Controller, ControllerError, NominalInverse
from pycontrol.learning.artifact import Artifact
from pycontrol.model.dynamics import NominalModel

#: Default weight of the command change, relative to the servo's unit DC gain.
DEFAULT_WEIGHT = 1e-6


@dataclass
class HeldCommandTable(Controller, Artifact):
    """A command given as its held samples (the result of ILC trials); it only drives the
    trajectory it was made for (same hold grid).

    Attributes
    ----------
    t : (N,) hold instants [s], increasing.
    u : (N, 2) the command held from each instant [rad].
    """

    FORMAT = "pycontrol.ilc_table/1"
    KIND = "ILC command table"

    t: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    label: str = "ILC"

    def __post_init__(self):
        t, u = np.asarray(self.t, float), np.asarray(self.u, float)
        if t.ndim != 1 or u.shape != (t.size, 2) or t.size < 2:
            raise ControllerError(f"{self.label}: a command table needs t (N,) and u (N, 2), N >= 2; "
                                  f"got {t.shape} and {u.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(u)) and np.all(np.diff(t) > 0)):
            raise ControllerError(f"{self.label}: a command table needs finite values and increasing t")
        self.t, self.u = t, u

    def to_dict(self) -> dict:
        return {"format": self.FORMAT, "t": self.t.tolist(), "u": self.u.tolist()}

    @classmethod
    def from_dict(cls, data: dict, *, where: str = "command table") -> "HeldCommandTable":
        if not isinstance(data, dict) or data.get("format") != cls.FORMAT:
            raise ControllerError(f"{where}: not a {cls.KIND} ({cls.FORMAT})")
        try:
            return cls(t=np.asarray(data["t"], float), u=np.asarray(data["u"], float))
        except ControllerError as exc:
            raise ControllerError(f"{where}: {exc}") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise ControllerError(f"{where}: malformed {cls.KIND}: {exc!r}") from None

    def parametric(self):
        raise ControllerError(f"{self.label}: a held command table has no continuous form")

    def command(self, trajectory, *, dt: float, hold: str = "average") -> Command:
        grid = trajectory.grid(dt)
        if grid.shape != self.t.shape or not np.allclose(grid, self.t, rtol=0, atol=1e-12):
            raise ControllerError(f"{self.label}: the command table was learned on another trajectory or hold")
        return Command(t=self.t, u=self.u, controller=self.label, hold=hold)


def servo_filter(model: NominalModel, joint: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the discrete transfer function from the held command to the joint angle at
    the hold instants, for joint ``joint`` (0 or 1) of ``model`` (see the module docstring)."""
    from scipy.signal import cont2discrete

    p = model.parameters
    j = joint + 1
    gain = p[f"Kp{j}"] * p[f"Kv{j}"] * p[f"Kt{j}"]
    inertia = model.linear_coefficients()[joint, 2] * gain  # M_jj
    damping = p[f"Kv{j}"] * p[f"Kt{j}"] + p[f"D{j}"]
    b, a, _ = cont2discrete(([gain], [inertia, damping, gain]), dt, method="zoh")
    return np.ravel(b), np.ravel(a)


def update(error: np.ndarray, filters, *, weight: float = DEFAULT_WEIGHT) -> np.ndarray:
    """The norm-optimal command change (N, 2) [rad] for the joint error (N, 2) [rad].

    Parameters
    ----------
    error : numpy.ndarray
        (N, 2) [rad], the joint error at the hold instants.
    filters : sequence of tuple
        Per joint the servo filter ``(b, a)`` of
        [`servo_filter`][pycontrol.control.ilc.servo_filter].
    weight : float
        The command-change weight ``w``.

    Notes
    -----
    ``G = A^-1 B`` with ``A`` and ``B`` the banded lower-triangular Toeplitz matrices of
    the filter's denominator and numerator (zero initial state), so the minimizer of
    ``|e - G du|^2 + w |du|^2`` is ``du = B^T mu`` with ``(w A A^T + B B^T) mu = A e``
    (the optimality conditions with ``y = G du`` as a variable, ``y`` and its multiplier
    eliminated): a banded symmetric positive definite system, solved by banded Cholesky
    in O(N), exact to rounding. (Conjugate gradients on the normal equations, used
    before, did not converge in 2000 iterations at the default weight over 10 000
    holds: its step was off by 0.1 % at 2000 holds.)
    """
    from scipy import sparse
    from scipy.linalg import LinAlgError, solveh_banded

    out = np.empty_like(error)
    n = error.shape[0]
    for j, (b, a) in enumerate(filters):
        b, a = np.asarray(b, float) / a[0], np.asarray(a, float) / a[0]
        width = max(b.size, a.size)

        def toeplitz(c):
            return sparse.diags([np.full(n, ci) for ci in c], [-i for i in range(c.size)], shape=(n, n), format="csr")

        big_a, big_b = toeplitz(a), toeplitz(b)
        m = (weight * (big_a @ big_a.T) + big_b @ big_b.T).todia()
        bands = np.zeros((width, n))  # upper form: row width-1-d holds the d-th superdiagonal
        for d in range(width):
            bands[width - 1 - d, d:] = m.diagonal(d)
        try:
            mu = solveh_banded(bands, big_a @ error[:, j])
        except LinAlgError as exc:
            raise ControllerError(f"ILC: the update of joint {j + 1} failed (banded Cholesky: {exc})") from None
        out[:, j] = big_b.T @ mu
    return out


@dataclass
class IlcResult:
    """Trials of ILC on one motion.

    Attributes
    ----------
    controller : the last trial's command, to drive the plant with.
    e_rms_joint_rad : per trial (0 = the nominal inverse), the paper's E_rms on (q1, q2).
    """

    controller: HeldCommandTable
    e_rms_joint_rad: list[float]

    def summary(self) -> dict:
        return {"trials": len(self.e_rms_joint_rad) - 1, "e_rms_joint_rad": self.e_rms_joint_rad}


def iterate(trajectory, *, model: NominalModel, trials: int, params: dict | None = None, fmu=None, dt: float,
            hold: str = "average", interface: str = "CoSimulation", weight: float = DEFAULT_WEIGHT) -> IlcResult:
    """Run ``trials`` ILC trials on the plant along ``trajectory``, from the nominal inverse.

    Parameters
    ----------
    trajectory : the repeated motion.
    model : the nominal model (trial 0's command and the servo model ``G``).
    trials : how many corrections (>= 1); the plant is driven ``trials`` times.
    params, fmu, dt, hold, interface : as :func:`pycontrol.control.drive.drive`.
    weight : the command-change weight.
    """
    from pycontrol.control.drive import drive
    from pycontrol.control.metrics import e_rms

    if not (isinstance(trials, int) and trials >= 1):
        raise ControllerError(f"ILC: trials = {trials!r}: must be an integer >= 1")
    if not (math.isfinite(weight) and weight > 0):
        raise ControllerError(f"ILC: weight = {weight!r}: must be a finite number > 0")
    command = NominalInverse(model).command(trajectory, dt=dt, hold=hold)
    table = HeldCommandTable(t=command.t, u=command.u)
    desired = trajectory(command.t, order=0).q
    filters = [servo_filter(model, j, dt) for j in range(2)]
    history = []
    for trial in range(trials + 1):
        run = drive(table, trajectory, params=params, fmu=fmu, dt=dt, hold=hold, interface=interface)
        error = desired - run.result.q
        history.append(e_rms(desired, run.result.q))
        if trial == trials:
            break
        table = HeldCommandTable(t=command.t, u=table.u + update(error, filters, weight=weight))
    return IlcResult(controller=table, e_rms_joint_rad=history)
