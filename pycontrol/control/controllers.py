"""Feedforward controllers behind one interface: objective trajectory in, held command out.

Every controller defines its command for continuous time, ``u_c(t) = F(q_d, qd_d, qdd_d)``,
once, as a CasADi function of the motion and its parameters (:meth:`Controller.parametric`,
built from the same definitions as the rest of the toolkit:
:attr:`pycontrol.model.dynamics.NominalModel.symbolic`, the networks' ``joint_function``).
Everything else derives from it: :meth:`Controller.continuous` evaluates it on arrays
through a kernel compiled once per controller structure (:mod:`pycontrol.kernels`; the
parameters are an input, so every network of a shape shares it), and the controller FMU
(:mod:`pycontrol.export.controller_fmu`) compiles :meth:`Controller.symbolic` (the same
function, parameters as constants) to C through CasADi's code generation. A new
controller implements :meth:`~Controller.parametric` (and, if it refuses some motions,
:meth:`~Controller.check`), nothing else.

The one shared :meth:`Controller.command` turns ``u_c`` into the samples ``u[k]`` the
plant holds over ``[t_k, t_k + dt)`` (the semantics of :mod:`pycontrol.plant`). The hold
rule is applied there, for every controller alike, through the nodes and weights of
:func:`pycontrol.control.hold.hold_quadrature` (which the controller FMU uses too):

* ``"average"`` (default): ``u[k]`` is the mean of ``u_c`` over the hold interval
  (Gauss-Legendre split at the time law's switch times, refined where the smoothed
  Coulomb sign switches). The hold then delivers
  the same impulse as the continuous command, which cancels the first-order effect of the
  hold on the motion;
* ``"midpoint"``: ``u[k] = u_c(t_k + dt/2)``, the same to O(dt^2);
* ``"start"``: ``u[k] = u_c(t_k)``, the naive rule: the command acts on average half a
  period late (an error floor whatever the controller, far above the other two rules').

On smooth motions the average and the midpoint rule are alike; where the time law
switches inside a hold (corners, time-optimal laws) only the average is right, hence the
default. The teaching patterns are taken at the hold midpoints
(:mod:`pycontrol.learning.patterns`), inside the holds the network is evaluated at.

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

import casadi as ca
import numpy as np

from pycontrol.control.hold import HOLD_RULES, HoldQuadrature, hold_quadrature
from pycontrol.model.dynamics import NominalModel
from pycontrol.errors import ContourError
from pycontrol.learning.envelope import FEATURE_WORDS
from pycontrol.learning.network import FEATURE_UNITS, GaussianNetwork, joint_function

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


def _motion_symbols(n_theta: int):
    """(q, qd, qdd) (2,) each and the parameter vector theta (n_theta,)."""
    return ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("qdd", 2), ca.SX.sym("theta", n_theta)


def _tag(value: float) -> str:
    """A float as part of a CasADi function name (letters, digits, single underscores)."""
    return repr(float(value)).replace(".", "p").replace("-", "m").replace("+", "")


def _function(name: str, q, qd, qdd, theta, u) -> ca.Function:
    return ca.Function(name, [q, qd, qdd, theta], [u], ["q", "qd", "qdd", "theta"], ["u"])


class Controller(ABC):
    """A feedforward controller: desired motion in, command out."""

    #: Short name used in reports.
    label: str = "controller"

    @abstractmethod
    def parametric(self) -> tuple[ca.Function, np.ndarray]:
        """``(f, theta)``: the continuous-time command as a CasADi function
        ``f(q, qd, qdd, theta) -> u`` (joint angles [rad], velocities [rad/s], accelerations
        [rad/s^2] of the desired motion, each (2,); the position command [rad], (2,)) and
        this controller's parameters ``theta`` (P,). ``f`` depends on the controller's
        structure only, and its name says which (one compiled kernel serves every network
        of a shape)."""

    def check(self, q, qd, qdd) -> None:
        """Raise :class:`ControllerError` if the controller refuses the desired motion
        (N, 2) arrays; the default accepts any."""

    def _parametric(self) -> tuple[ca.Function, np.ndarray]:
        cached = self.__dict__.get("_parametric_cache")
        if cached is None:
            f, theta = self.parametric()
            theta = np.ascontiguousarray(theta, dtype=float).ravel()
            shapes = ([f.size_in(i) for i in range(f.n_in())], [f.size_out(i) for i in range(f.n_out())])
            if shapes != ([(2, 1)] * 3 + [(theta.size, 1)], [(2, 1)]):
                raise ControllerError(f"{self.label}: parametric() must give a function (q, qd, qdd, theta) -> u, "
                                      f"each (2,), theta ({theta.size},); got inputs {shapes[0]}, outputs {shapes[1]}")
            cached = self.__dict__["_parametric_cache"] = (f, theta)
        return cached

    def symbolic(self) -> ca.Function:
        """The continuous-time command as a CasADi function ``(q, qd, qdd) -> u``, each (2,),
        with this controller's parameters as constants (for code generation)."""
        f, theta = self._parametric()
        q, qd, qdd, _ = _motion_symbols(0)
        return ca.Function(f.name(), [q, qd, qdd], [f(q, qd, qdd, ca.DM(theta))], ["q", "qd", "qdd"], ["u"])

    def function(self) -> ca.Function:
        """:meth:`symbolic`, built once per controller."""
        f = self.__dict__.get("_function")
        if f is None:
            f = self.__dict__["_function"] = self.symbolic()
        return f

    def continuous(self, q, qd, qdd) -> np.ndarray:
        """The continuous-time command u_c (M, 2) [rad] for desired q, qd, qdd (M, 2):
        :meth:`parametric` evaluated at every row (compiled, :mod:`pycontrol.kernels`),
        after :meth:`check`."""
        from pycontrol.kernels import evaluate_rows

        q, qd, qdd = (np.atleast_2d(np.asarray(a, float)) for a in (q, qd, qdd))
        for name, a in (("q", q), ("qd", qd), ("qdd", qdd)):
            if a.ndim != 2 or a.shape[1] != 2 or a.shape != q.shape:
                raise ControllerError(f"{self.label}: {name} must be (M, 2) like q {q.shape}, got {a.shape}")
        self.check(q, qd, qdd)
        f, theta = self._parametric()
        return evaluate_rows(f, [q, qd, qdd], theta)[0]

    def hold_quadrature(self, trajectory, *, dt: float = DEFAULT_DT, hold: str = DEFAULT_HOLD) -> HoldQuadrature:
        """The nodes and weights of the hold rule along ``trajectory``, with the continuous
        command at them (see :func:`pycontrol.control.hold.hold_quadrature`; arguments
        as :meth:`command`)."""
        if hold not in HOLD_RULES:
            raise ControllerError(f"hold must be one of {HOLD_RULES}, not {hold!r}")
        if not (math.isfinite(dt) and 0 < dt <= trajectory.duration):
            raise ControllerError(f"dt = {dt!r}: must be > 0 and at most the duration {trajectory.duration}")
        return hold_quadrature(trajectory, lambda s: self.continuous(s.q, s.qd, s.qdd), dt=dt, rule=hold)

    def command(self, trajectory, *, dt: float = DEFAULT_DT, hold: str = DEFAULT_HOLD) -> Command:
        """Held commands over the whole trajectory.

        Parameters
        ----------
        trajectory : object with ``duration`` [s], ``grid(dt)``, ``law.switch_times`` and
            ``trajectory(t, order=2)`` returning a sample with ``q, qd, qdd`` (M, 2)
            (:class:`pycontrol.motion.trajectory.Trajectory`).
        dt : hold period [s] (the plant's sample time).
        hold : hold rule, one of :data:`HOLD_RULES` (see the module docstring).
        """
        held = self.hold_quadrature(trajectory, dt=dt, hold=hold).apply()
        if not np.all(np.isfinite(held.u)):
            raise ControllerError(f"{self.label}: non-finite command")
        return Command(t=held.t, u=held.u, controller=self.label, hold=hold)


@dataclass
class TaughtData(Controller):
    """The objective joint trajectory itself as command, ``u = q_d``."""

    label: str = "taught data"

    def parametric(self):
        q, qd, qdd, theta = _motion_symbols(0)
        return _function("taught_data", q, qd, qdd, theta, q), np.zeros(0)


@dataclass
class ModifiedTaughtData(Controller):
    """MTD: per-joint linear servo inverse with the joint's own inertia (no interference, no friction)."""

    nominal: NominalModel = field(default_factory=NominalModel)
    label: str = "MTD"

    def parametric(self):
        q, qd, qdd, theta = _motion_symbols(6)
        a = ca.reshape(theta, 2, 3)
        u = a[:, 0] * q + a[:, 1] * qd + a[:, 2] * qdd
        return _function("mtd", q, qd, qdd, theta, u), self.nominal.linear_coefficients()[:, :3].ravel(order="F")


@dataclass
class NominalInverse(Controller):
    """Eq. 12 with the nominal model: servo inverse, interference and friction."""

    nominal: NominalModel = field(default_factory=NominalModel)
    label: str = "nominal inverse"

    def parametric(self):
        q, qd, qdd, theta = _motion_symbols(len(self.nominal.names))
        u = self.nominal.symbolic(q, qd, qdd, theta)[0]
        return _function(f"nominal_inverse_s{_tag(self.nominal.sign_smoothing)}", q, qd, qdd, theta, u), self.nominal.p


def _check_range(network: GaussianNetwork, z: np.ndarray, label: str) -> None:
    peak = np.abs(z).max(axis=0)
    over = np.argwhere(peak > network.z_max)
    if over.size:
        j, e = over[0]
        name = network.inputs[e]
        raise ControllerError(
            f"{label}: the desired motion leaves the network's input range: the {FEATURE_WORDS[name]} of joint {j + 1} "
            f"reaches {peak[j, e]:.4g} {FEATURE_UNITS[name]}, Z_max is {network.z_max[j, e]:.4g}")


def _gnn_shape(network: GaussianNetwork) -> str:
    return "_".join(f"{joint.n_units}x{joint.n_inputs}" for joint in network.joints)


def _gnn_size(network: GaussianNetwork) -> int:
    return len(network.nominal.names) + sum(joint.theta().size for joint in network.joints)


def _gnn_theta(network: GaussianNetwork) -> np.ndarray:
    return np.concatenate([network.nominal.p, *(joint.theta() for joint in network.joints)])


def network_output(network: GaussianNetwork, q, qd, qdd, p, theta):
    """Eq. 16 on a desired motion, as CasADi expressions: the inputs ``Z_j`` of every joint's
    network from the nominal model (:attr:`NominalModel.symbolic` with parameters ``p``),
    then :func:`~pycontrol.learning.network.joint_function` with the networks' parameters
    ``theta`` (both joints' :meth:`JointNetwork.theta`, concatenated); (2,)."""
    _, _, interference, friction = network.nominal.symbolic(q, qd, qdd, p)
    outputs, offset = [], 0
    for j, joint in enumerate(network.joints):
        size = joint.theta().size
        z = ca.vertcat(q[j], qd[j], qdd[j], interference[j], *([friction[j]] if network.friction else []))
        outputs.append(joint_function(joint.n_units, joint.n_inputs)(z, theta[offset:offset + size]))
        offset += size
    return ca.vertcat(*outputs)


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

    def check(self, q, qd, qdd) -> None:
        _check_range(self.network, self.network.features(q, qd, qdd), self.label)

    def parametric(self):
        q, qd, qdd, theta = _motion_symbols(_gnn_size(self.network))
        n = len(self.network.nominal.names)
        u = network_output(self.network, q, qd, qdd, theta[:n], theta[n:])
        name = f"gnn_{_gnn_shape(self.network)}_s{_tag(self.network.sign_smoothing)}"
        return _function(name, q, qd, qdd, theta, u), _gnn_theta(self.network)


@dataclass
class ResidualGnn(GnnController):
    """Beyond the paper: nominal inverse dynamics plus a network of the residual.

    The network (same form as eq. 16) is trained on ``u_applied - u_nominal(actual motion)``
    (see ``residual_of`` of :func:`pycontrol.control.teaching.collect_patterns`), so it only has to hold what the
    nominal model gets wrong. Refuses motions outside Z_max like :class:`GnnController`.
    """

    label: str = "nominal + GNN residual"

    def parametric(self):
        q, qd, qdd, theta = _motion_symbols(_gnn_size(self.network))
        n = len(self.network.nominal.names)
        p, network = theta[:n], theta[n:]
        nominal = self.network.nominal
        u = nominal.symbolic(q, qd, qdd, p)[0] + network_output(self.network, q, qd, qdd, p, network)
        name = f"gnn_residual_{_gnn_shape(self.network)}_s{_tag(nominal.sign_smoothing)}"
        return _function(name, q, qd, qdd, theta, u), _gnn_theta(self.network)


@dataclass
class GatedResidualGnn(Controller):
    """The project's default learned controller (``gnn``): the nominal inverse dynamics plus
    the gated residual network's correction (:mod:`pycontrol.learning.residual`), which
    falls to zero outside the training envelope. It accepts any motion: outside the
    envelope it commands the nominal inverse."""

    network: object
    label: str = "GNN, gated residual"

    def parametric(self):
        f, theta = self.network.function(), self.network.theta()
        q, qd, qdd, symbol = _motion_symbols(theta.size)
        u_nominal, correction, _, _ = f(q, qd, qdd, symbol)
        return _function(f"{f.name()}_command", q, qd, qdd, symbol, u_nominal + correction), theta
