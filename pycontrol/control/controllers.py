"""Feedforward controllers behind one interface: objective trajectory in, held command out.

Every controller defines its command for continuous time, ``u_c(t) = F(q_d, qd_d, qdd_d)``
(:meth:`Controller.continuous`); the one shared :meth:`Controller.command` turns it into
the samples ``u[k]`` the plant holds over ``[t_k, t_k + dt)`` (the semantics of
:mod:`pycontrol.plant`). The hold rule is applied there, for every controller alike:

* ``"average"`` (default): ``u[k]`` is the mean of ``u_c`` over the hold interval
  (:func:`pycontrol.motion.trajectory.hold_average`: Gauss-Legendre split at the time law's
  switch times, refined where the smoothed Coulomb sign switches). The hold then delivers
  the same impulse as the continuous command, which cancels the first-order effect of the
  hold on the motion;
* ``"midpoint"``: ``u[k] = u_c(t_k + dt/2)``, the same to O(dt^2);
* ``"start"``: ``u[k] = u_c(t_k)``, the naive rule: the command acts on average half a
  period late (an error floor of ~0.0044 mm on the Table 1 circle whatever the controller).

Measured with the nominal inverse on a plant equal to the nominal model (Cartesian E_rms
[mm], 1 ms / 10 ms hold):

==========================  ===================  ===================  =================
objective trajectory        average (default)    midpoint             start
==========================  ===================  ===================  =================
Table 1 circle, 10 s        9.4e-7 / 1.1e-4      8.5e-7 / 1.1e-4      4.4e-3 / 4.4e-2
Fig. 10 circle, 1 s         5.2e-5 / 5.1e-3      3.4e-5 / 4.4e-3      4.3e-2 / 4.3e-1
Fig. 7 corner (bang-bang)   6.5e-5 / 0.12        2.1e-3 / 0.14        6.6e-2 / 0.72
==========================  ===================  ===================  =================

On smooth motions the two are alike; where the time law switches inside a hold (corners,
time-optimal laws) only the average is right, hence the default. The teaching patterns are
taken at the hold midpoints (:mod:`pycontrol.learning.fit`), inside the holds the network is
evaluated at.

The trajectory is evaluated analytically (``traj(t, order=2)``) at the quadrature nodes,
not by the paper's backward differences of sampled q_d (which add a one-sample delay),
on the hold grid :meth:`pycontrol.motion.trajectory.Trajectory.grid` (whose last instant is at
or just past the motion's end; time laws are defined beyond it).

Controllers (the paper's baselines and the network):

* :class:`TaughtData`: ``u = q_d``.
* :class:`ModifiedTaughtData` (MTD, Goto et al.): each joint's linear servo inverted,
  ``u = q + qd/Kp + M_jj qdd/(Kp Kv Kt)`` with the joint's own inertia; no interference,
  no friction.
* :class:`NominalInverse`: eq. 12 with the nominal model (interference and friction).
* :class:`GnnController`: eq. 16 with a :class:`pycontrol.learning.network.GaussianNetwork` (untrained,
  NFC or FC); it refuses desired motions outside the network's input range Z_max.
* :class:`ResidualGnn` (beyond the paper): nominal inverse plus a network trained on the
  nominal inverse's residual.

:func:`drive` runs a controller through the plant FMU with the plant starting on the
trajectory: ``q(0) = q_d(0)``, ``qd(0) = qd_d(0)`` through the FMU parameters
``q1_0 q2_0 qd1_0 qd2_0``, the same for every controller.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from pycontrol.model.dynamics import NominalModel
from pycontrol.errors import ContourError
from pycontrol.learning.network import FEATURE_UNITS, GaussianNetwork

HOLD_RULES = ("average", "midpoint", "start")
DEFAULT_HOLD = "average"
DEFAULT_DT = 1e-3


class ControllerError(ContourError):
    """A controller cannot produce a command for the trajectory it was given."""


@dataclass
class Command:
    """Held commands for the plant.

    Attributes
    ----------
    t : (N,) [s] hold instants, spacing ``dt``.
    u : (N, 2) [rad], ``u[k]`` held over ``[t[k], t[k] + dt)``.
    controller : the controller's label.
    hold : the hold rule used.
    """

    t: np.ndarray
    u: np.ndarray
    controller: str
    hold: str


class Controller(ABC):
    """A feedforward controller: desired motion in, command out."""

    #: Short name used in reports.
    label: str = "controller"

    @abstractmethod
    def continuous(self, q, qd, qdd) -> np.ndarray:
        """The continuous-time command u_c (M, 2) [rad] for desired q, qd, qdd (M, 2)."""

    def command(self, trajectory, *, dt: float = DEFAULT_DT, hold: str = DEFAULT_HOLD) -> Command:
        """Held commands over the whole trajectory.

        Parameters
        ----------
        trajectory : object with ``duration`` [s] and ``trajectory(t, order=2)`` returning a
            sample with ``q, qd, qdd`` (M, 2) (:class:`pycontrol.motion.trajectory.Trajectory`).
        dt : hold period [s] (the plant's sample time).
        hold : hold rule, one of :data:`HOLD_RULES` (see the module docstring).
        """
        if hold not in HOLD_RULES:
            raise ControllerError(f"hold must be one of {HOLD_RULES}, not {hold!r}")
        from pycontrol.motion.trajectory import hold_average

        if not (math.isfinite(dt) and 0 < dt <= trajectory.duration):
            raise ControllerError(f"dt = {dt!r}: must be > 0 and at most the duration {trajectory.duration}")
        if hold == "average":
            held = hold_average(trajectory, lambda s: self.continuous(s.q, s.qd, s.qdd), dt=dt)
            t, u = held.t, held.u
        else:
            t = trajectory.grid(dt)
            s = trajectory(t + (0.5 * dt if hold == "midpoint" else 0.0), order=2)
            u = np.asarray(self.continuous(s.q, s.qd, s.qdd), float)
        if not np.all(np.isfinite(u)):
            raise ControllerError(f"{self.label}: non-finite command")
        return Command(t=t, u=u, controller=self.label, hold=hold)


@dataclass
class TaughtData(Controller):
    """The objective joint trajectory itself as command, ``u = q_d``."""

    label: str = "taught data"

    def continuous(self, q, qd, qdd) -> np.ndarray:
        return np.asarray(q, float)


@dataclass
class ModifiedTaughtData(Controller):
    """MTD: per-joint linear servo inverse with the joint's own inertia (no interference, no friction)."""

    nominal: NominalModel = field(default_factory=NominalModel)
    label: str = "MTD"

    def continuous(self, q, qd, qdd) -> np.ndarray:
        a = self.nominal.linear_coefficients()
        return a[:, 0] * np.asarray(q) + a[:, 1] * np.asarray(qd) + a[:, 2] * np.asarray(qdd)


@dataclass
class NominalInverse(Controller):
    """Eq. 12 with the nominal model: servo inverse, interference and friction."""

    nominal: NominalModel = field(default_factory=NominalModel)
    label: str = "nominal inverse"

    def continuous(self, q, qd, qdd) -> np.ndarray:
        return self.nominal.inverse(q, qd, qdd)["u"]


def _check_range(network: GaussianNetwork, z: np.ndarray, label: str) -> None:
    peak = np.abs(z).max(axis=0)
    over = np.argwhere(peak > network.z_max)
    if over.size:
        j, e = over[0]
        name = network.inputs[e]
        raise ControllerError(
            f"{label}: the desired motion leaves the network's input range: {name} of joint {j + 1} "
            f"reaches {peak[j, e]:.4g} {FEATURE_UNITS[name]}, Z_max is {network.z_max[j, e]:.4g}")


@dataclass
class GnnController(Controller):
    """Eq. 16: the Gaussian network as feedforward controller.

    Refuses (ControllerError) a desired motion whose inputs exceed the network's Z_max:
    the appendix lets the output fall to zero there, we say so instead.
    """

    network: GaussianNetwork
    label: str = "GNN"

    def __post_init__(self):
        if not isinstance(self.network, GaussianNetwork):
            raise ControllerError(f"{self.label}: network must be a GaussianNetwork, "
                                  f"got {type(self.network)}")

    def continuous(self, q, qd, qdd) -> np.ndarray:
        z = self.network.features(q, qd, qdd)
        _check_range(self.network, z, self.label)
        return self.network.evaluate(z)


@dataclass
class ResidualGnn(GnnController):
    """Beyond the paper: nominal inverse dynamics plus a network of the residual.

    The network (same form as eq. 16) is trained on ``u_applied - u_nominal(actual motion)``
    (see :func:`pycontrol.learning.fit.residual_patterns`), so it only has to hold what the
    nominal model gets wrong. Refuses motions outside Z_max like :class:`GnnController`.
    """

    label: str = "nominal + GNN residual"

    def continuous(self, q, qd, qdd) -> np.ndarray:
        return self.network.nominal.inverse(q, qd, qdd)["u"] + super().continuous(q, qd, qdd)


@dataclass
class GatedResidualGnn(Controller):
    """The project's default learned controller (``gnn``): the nominal inverse dynamics plus
    the gated residual network's correction (:mod:`pycontrol.learning.residual`), which
    falls to zero outside the training envelope. It accepts any motion: outside the
    envelope it commands the nominal inverse."""

    network: object
    label: str = "GNN, gated residual"

    def continuous(self, q, qd, qdd) -> np.ndarray:
        nominal = self.network.nominal
        return nominal.inverse(q, qd, qdd)["u"] + self.network.correction(self.network.features(q, qd, qdd))
