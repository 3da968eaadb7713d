"""Nominal dynamics of the arm (paper eqs. 12-15), once, in CasADi.

Everything that needs the model's equations on the controller side uses this module:
the GNN inputs ``i_d``, ``f_d`` and initial weights, the MTD and nominal-inverse
baselines, torque checks of trajectories and the time-optimal problem. The plant itself
is the Modelica model (:mod:`pycontrol.plant.modelica`); the tests cross-check the two.

Equations (glitches of the printed paper corrected, see ``docs/paper-notes.md#interference``)::

    M_j qdd_j + Kv_j Kt_j qd_j + Kp_j Kv_j Kt_j q_j + i_j + f_j = Kp_j Kv_j Kt_j u_j
    M_1 = k1^2 JM1 + m1 lg1^2 + m2 (l1^2 + lg2^2) + m1 l1^2/3 + m2 l2^2/3
    M_2 = k2^2 JM2 + m2 lg2^2 + m2 l2^2/3
    i_1 = 2a cos(q2) qdd1 + (b + a cos q2) qdd2 - 2a qd1 qd2 sin q2 - a qd2^2 sin q2
    i_2 = (b + a cos q2) qdd1 + a qd1^2 sin q2
    f_j = D_j qd_j + mu_j sgn(qd_j)
    a = m2 l1 lg2,  b = m2 lg2^2 + m2 l2^2/3

Units: q [rad], qd [rad/s], qdd [rad/s^2], torques [N.m], u [rad].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import casadi as ca
import numpy as np

from pycontrol.errors import ContourError

#: Parameter names of the nominal model, in the order of the CasADi parameter vector.
#: The same names (and SI units) as the plant FMU's parameters.
PARAMETER_NAMES = (
    "Kp1", "Kp2", "Kv1", "Kv2", "Kt1", "Kt2", "k1", "k2", "JM1", "JM2",
    "m1", "m2", "l1", "l2", "lg1", "lg2", "D1", "D2", "mu1", "mu2",
)

#: The paper's values (section IV.1; Table 1 case 1 friction).
PAPER_PARAMETERS = {
    "Kp1": 25.0, "Kp2": 25.0, "Kv1": 150.0, "Kv2": 150.0, "Kt1": 0.104, "Kt2": 0.061,
    "k1": 160.0, "k2": 161.0, "JM1": 4.0e-7, "JM2": 2.7e-7, "m1": 2.86, "m2": 2.19,
    "l1": 0.25, "l2": 0.215, "lg1": 0.11, "lg2": 0.105,
    "D1": 0.008, "D2": 0.008, "mu1": 0.0008, "mu2": 0.0008,
}

_POSITIVE = {"Kp1", "Kp2", "Kv1", "Kv2", "Kt1", "Kt2", "k1", "k2", "m1", "m2", "l1", "l2"}


class ParameterError(ContourError):
    """A nominal-model parameter is missing, unknown, non-finite or out of range."""


def check_parameters(values: dict[str, float], *, where: str = "parameters") -> dict[str, float]:
    """Return a complete, validated copy of ``values`` (paper defaults fill the gaps).

    Every problem is reported at once, naming the key.
    """
    problems = [f"{where}.{k}: unknown parameter; known: {', '.join(PARAMETER_NAMES)}"
                for k in values if k not in PAPER_PARAMETERS]
    merged = {**PAPER_PARAMETERS, **{k: v for k, v in values.items() if k in PAPER_PARAMETERS}}
    for key, value in merged.items():
        if key not in values:
            continue
        try:
            value = float(value)
        except (TypeError, ValueError):
            problems.append(f"{where}.{key} = {value!r}: expected a number")
            continue
        if not math.isfinite(value):
            problems.append(f"{where}.{key} = {value!r}: expected a finite number")
        elif key in _POSITIVE and value <= 0:
            problems.append(f"{where}.{key} = {value!r}: must be > 0")
        elif value < 0:
            problems.append(f"{where}.{key} = {value!r}: must be >= 0")
        merged[key] = value
    if problems:
        raise ParameterError("\n".join(problems))
    return merged


def _sign(v: ca.SX, smoothing: float) -> ca.SX:
    return ca.sign(v) if smoothing == 0 else ca.tanh(v / smoothing)


@dataclass(frozen=True)
class NominalModel:
    """The nominal inverse dynamics for one parameter set.

    Parameters
    ----------
    parameters : name -> value, SI units; missing names take the paper's values.
    sign_smoothing : 0 for the paper's exact ``sgn`` in the Coulomb term, else the
        velocity [rad/s] of a ``tanh(qd / v)`` regularization (the plant's ``v_fric``).
    """

    parameters: dict[str, float] = field(default_factory=dict)
    sign_smoothing: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "parameters", check_parameters(self.parameters))
        if not (math.isfinite(self.sign_smoothing) and self.sign_smoothing >= 0):
            raise ParameterError(f"sign_smoothing = {self.sign_smoothing!r}: must be >= 0")

    @property
    def p(self) -> np.ndarray:
        """Parameter vector in :data:`PARAMETER_NAMES` order, shape (20,)."""
        return np.array([self.parameters[k] for k in PARAMETER_NAMES])

    @cached_property
    def _symbols(self):
        q, qd, qdd = (ca.SX.sym(n, 2) for n in ("q", "qd", "qdd"))
        p = dict(zip(PARAMETER_NAMES, ca.vertsplit(ca.SX.sym("p", len(PARAMETER_NAMES)))))
        return q, qd, qdd, p

    @cached_property
    def _expressions(self):
        q, qd, qdd, p = self._symbols
        a = p["m2"] * p["l1"] * p["lg2"]
        b = p["m2"] * p["lg2"] ** 2 + p["m2"] * p["l2"] ** 2 / 3
        m_own = ca.vertcat(
            p["k1"] ** 2 * p["JM1"] + p["m1"] * p["lg1"] ** 2
            + p["m2"] * (p["l1"] ** 2 + p["lg2"] ** 2) + p["m1"] * p["l1"] ** 2 / 3
            + p["m2"] * p["l2"] ** 2 / 3,
            p["k2"] ** 2 * p["JM2"] + b)
        c2, s2 = ca.cos(q[1]), ca.sin(q[1])
        interference = ca.vertcat(
            2 * a * c2 * qdd[0] + (b + a * c2) * qdd[1]
            - 2 * a * qd[0] * qd[1] * s2 - a * qd[1] ** 2 * s2,
            (b + a * c2) * qdd[0] + a * qd[0] ** 2 * s2)
        friction = ca.vertcat(*[
            p[f"D{j}"] * qd[j - 1] + p[f"mu{j}"] * _sign(qd[j - 1], self.sign_smoothing)
            for j in (1, 2)])
        kp = ca.vertcat(p["Kp1"], p["Kp2"])
        kvkt = ca.vertcat(p["Kv1"] * p["Kt1"], p["Kv2"] * p["Kt2"])
        torque = m_own * qdd + interference + friction  # link-side torque the motor must give
        u = q + (kvkt * qd + torque) / (kp * kvkt)
        mass = ca.blockcat([[m_own[0] + 2 * a * c2, b + a * c2], [b + a * c2, m_own[1]]])
        return dict(m_own=m_own, interference=interference, friction=friction,
                    torque=torque, u=u, mass=mass, kp=kp, kvkt=kvkt)

    def _function(self, name: str, outputs: list[str]) -> ca.Function:
        q, qd, qdd, p = self._symbols
        pv = ca.vertcat(*p.values())
        e = self._expressions
        return ca.Function(name, [q, qd, qdd, pv], [e[o] for o in outputs],
                           ["q", "qd", "qdd", "p"], outputs)

    @cached_property
    def symbolic(self) -> ca.Function:
        """CasADi function ``(q, qd, qdd, p) -> (u, torque, interference, friction)``,
        each (2,); ``p`` is the (20,) parameter vector. For building larger problems."""
        return self._function("nominal_inverse_dynamics", ["u", "torque", "interference", "friction"])

    @cached_property
    def mass_matrix_function(self) -> ca.Function:
        """CasADi function ``(q, p) -> M(q)`` (2x2) of the links with reflected motor inertia."""
        q, _, _, p = self._symbols
        return ca.Function("mass_matrix", [q, ca.vertcat(*p.values())], [self._expressions["mass"]],
                           ["q", "p"], ["M"])

    def inverse(self, q, qd, qdd) -> dict[str, np.ndarray]:
        """Evaluate eq. 12 along a trajectory.

        Parameters
        ----------
        q, qd, qdd : array_like, shape (N, 2) or (2,)
            Joint angle [rad], velocity [rad/s], acceleration [rad/s^2].

        Returns
        -------
        dict with ``u`` [rad] (the command), ``torque`` [N.m] (motor torque demanded),
        ``interference`` and ``friction`` [N.m] (the features i_d, f_d); each (N, 2).
        """
        from pycontrol.kernels import evaluate_rows

        q, qd, qdd = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, qd, qdd))
        if not (q.shape == qd.shape == qdd.shape and q.ndim == 2 and q.shape[1] == 2):
            raise ParameterError(f"q, qd, qdd must be (N, 2) alike, got {q.shape}, {qd.shape}, {qdd.shape}")
        # compiled once per machine (pycontrol.kernels): CasADi's virtual machine evaluates
        # column by column, seconds for the quadrature nodes of a 10 s trajectory
        out = evaluate_rows(self.symbolic, [q, qd, qdd], self.p)
        return dict(zip(("u", "torque", "interference", "friction"), out))

    def mass_matrix(self, q) -> np.ndarray:
        """M(q), shape (2, 2), for one configuration q (2,) [rad]."""
        return np.asarray(self.mass_matrix_function(np.asarray(q, float), self.p))

    def linear_coefficients(self) -> np.ndarray:
        """Eq. 12 divided through by Kp Kv Kt: ``u = a_q q + a_qd qd + a_qdd qdd + a_i i + a_f f``.

        Returns the positive coefficients a, shape (2, 5), per joint in the order
        (q, qd, qdd, i, f): the ``a`` of the appendix's eq. A.4.
        """
        p = self.parameters
        _, _, _, psym = self._symbols
        own = ca.Function("own_inertia", [ca.vertcat(*psym.values())], [self._expressions["m_own"]])
        rows = []
        for j, m in zip((1, 2), np.asarray(own(self.p)).ravel()):
            kp, kvkt = p[f"Kp{j}"], p[f"Kv{j}"] * p[f"Kt{j}"]
            rows.append([1.0, 1.0 / kp, m / (kp * kvkt), 1.0 / (kp * kvkt), 1.0 / (kp * kvkt)])
        return np.array(rows)


@lru_cache(maxsize=8)
def _path_coefficient_function(p: tuple[float, ...]) -> ca.Function:
    """CasADi ``(q, dq, ddq) -> (A, B, V, C, M)`` of :func:`path_torque_coefficients` for
    the parameter vector ``p`` (embedded: fewer operations per point)."""
    model = NominalModel()
    a, w = ca.SX.sym("sddot"), ca.SX.sym("sdot")
    q, dq, ddq = (ca.SX.sym(n, 2) for n in ("q", "dq", "ddq"))
    torque = model.symbolic(q, dq * w, dq * a + ddq * w ** 2, ca.DM(p))[1]
    at_rest = lambda e: ca.substitute(e, ca.vertcat(a, w), ca.DM.zeros(2))  # noqa: E731
    coef_a = at_rest(ca.jacobian(torque, a))
    coef_b = at_rest(ca.vertcat(*[ca.hessian(torque[j], w)[0] / 2 for j in range(2)]))
    coef_v = at_rest(ca.jacobian(torque, w))
    coulomb = ca.substitute(torque, ca.vertcat(a, w), ca.DM([0.0, 1.0])) - coef_b - coef_v
    mass = ca.vec(model.mass_matrix_function(q, ca.DM(p)))
    outputs = [ca.simplify(e) for e in (coef_a, coef_b, coef_v, coulomb, mass)]
    return ca.Function("path_torque_coefficients", [q, dq, ddq], outputs,
                       ["q", "dq", "ddq"], ["A", "B", "V", "C", "M"])


def path_torque_coefficients(model: NominalModel, q, dq, ddq) -> dict[str, np.ndarray]:
    """The motor torque along a path, split by its dependence on the path speed.

    Along a path ``q(s)`` with ``q' = dq``, ``q'' = ddq``, moving forward (``sdot > 0``)::

        torque = A sddot + B sdot^2 + V sdot + C

    with ``A = M q'``, ``B = M q'' + (Coriolis/centrifugal in q')``, ``V = D q'`` (viscous
    friction) and ``C = mu sgn(q')`` (Coulomb friction, exact sign whatever the model's
    ``sign_smoothing``: ``sgn(qd) = sgn(q')``). Derived from :attr:`NominalModel.symbolic`
    itself (derivatives in ``sddot`` and ``sdot``), so it always agrees with
    :meth:`NominalModel.inverse`.

    Parameters
    ----------
    q, dq, ddq : (N, 2) [rad], [rad/m], [rad/m^2] (or per unit of any path parameter)

    Returns
    -------
    dict of (N, 2) arrays ``A, B, V, C`` [N.m per unit of sddot, sdot^2, sdot, 1], and
    ``M`` (N, 2, 2), the mass matrix [kg m^2].
    """
    q, dq, ddq = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, dq, ddq))
    n = q.shape[0]
    out = _path_coefficient_function(tuple(model.p))(q.T, dq.T, ddq.T)  # column by column
    coefficients = {k: np.asarray(v).T for k, v in zip("ABVC", out[:4])}
    coefficients["M"] = np.asarray(out[4]).T.reshape(n, 2, 2).transpose(0, 2, 1)  # vec is column-major
    return coefficients
