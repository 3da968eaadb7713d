"""The controllers' model of the arm: inverse dynamics derived from the Modelica plant.

The plant is the Modelica package (:mod:`pycontrol.plant.modelica`, the FMU's source).
Everything on the controller side that needs the arm's equations (the nominal inverse,
the GNN inputs ``i_d`` and ``f_d``, MTD, the time laws' torque terms, the gated
residual's regressors) uses :class:`NominalModel`, whose equations are *derived* from that
same source, so a change to the Modelica model (a payload, another friction law) changes
the FMU and the controllers together.

The derivation (:func:`derive`): pymoca flattens the model to residuals
``F(der(x), x, z, u, p) = 0``. Given a motion, the states ``x = (q, qd)`` and their
derivatives ``(qd, qdd)`` are known; the command ``u`` and every algebraic variable ``z``
are the unknowns. Below torque saturation (the limits :data:`SATURATION_LIMITS` taken to
infinity) the equations are linear in them and are solved symbolically, equation by
equation, as :func:`pycontrol.plant.modelica.load_model` solves the forward model. For the
shipped package the result is eq. 12 of the paper (``docs/paper-notes.md#interference``
gives it with the printed misprints corrected), plus the Stribeck excess of the plant's friction::

    M_j qdd_j + Kv_j Kt_j qd_j + Kp_j Kv_j Kt_j q_j + i_j + f_j = Kp_j Kv_j Kt_j u_j
    f_j = D_j qd_j + (mu_j + mu_s_j exp(-(qd_j / v_st)^2)) sgn(qd_j)

``tests/arm_oracle.py`` writes these by hand, as the independent oracle of the tests.

The Coulomb sign: the plant regularizes it as ``tanh(qd / v_fric)``; a model's
``sign_smoothing`` is that velocity, or 0 for the exact ``sgn`` (the paper's model: every
``tanh`` of an argument scaled by ``v_fric`` becomes ``sign``).

Units: q [rad], qd [rad/s], qdd [rad/s^2], torques [N.m], u [rad].
"""

from __future__ import annotations

import math
import hashlib
from dataclasses import asdict, dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from pycontrol.errors import ContourError, did_you_mean
from pycontrol.cache import current, locked
from pycontrol.plant import modelica as modelica_module
from pycontrol.plant.modelica import ExplicitModel, ModelError, Variable, _eliminate, load_model
from pycontrol.resources import modelica_dir

#: Parameters of the torque saturation: taken to +inf, the inverse is the one below saturation.
SATURATION_LIMITS = ("tau_max1", "tau_max2")
#: Parameter of the Coulomb regularization ``tanh(qd / v_fric)``: the model's ``sign_smoothing``.
REGULARIZATION = "v_fric"
#: Model variables the controllers read, per joint: the motor torque, the interference
#: torque ``i`` (eqs. 5-6) and the friction torque ``f``.
VARIABLES = {"torque": ("tau1", "tau2"), "interference": ("arm.i1", "arm.i2"),
             "friction": ("friction1.tau_f", "friction2.tau_f")}
OUTPUTS = ("u", "torque", "interference", "friction")


class ParameterError(ContourError):
    """A nominal-model parameter is missing, unknown, non-finite or out of range."""


@dataclass(frozen=True)
class DerivedDynamics:
    """The inverse dynamics of one Modelica source.

    Attributes
    ----------
    parameters : every parameter of the plant, with its unit, bounds and default.
    names : the parameters the inverse depends on, in declaration order: the vector ``p``.
    smooth : ``(q, qd, qdd (2,) each, p, v) -> (u, torque, interference, friction)`` (2,)
        each, with the Coulomb sign ``tanh(qd / v)``.
    exact : the same ``(q, qd, qdd, p)`` with the exact ``sgn``.
    initial : the parameters that only set the initial state (``q1_0`` ...): a simulation's
        start, not the arm's, so not the model's.
    """

    parameters: tuple[Variable, ...]
    names: tuple[str, ...]
    smooth: ca.Function
    exact: ca.Function
    initial: tuple[str, ...] = ()

    @property
    def defaults(self) -> dict[str, float]:
        """Every plant parameter's declared default, SI units (the initial state's too)."""
        return {v.name: v.start for v in self.parameters}


def _joint_states(model: ExplicitModel) -> tuple[list[int], list[int]]:
    """Indices of the positions and of their velocities among the states:
    ``der(x[pos[j]]) = x[vel[j]]``."""
    x, u, p = (ca.SX.sym(n, k) for n, k in (("x", len(model.states)), ("u", len(model.inputs)),
                                              ("p", len(model.parameters))))
    xdot = model.ode(x, u, p)
    names = {x[k].name(): k for k in range(x.numel())}
    pos, vel = [], []
    for k in range(x.numel()):
        if xdot[k].is_symbolic() and xdot[k].name() in names:
            pos.append(k)
            vel.append(names[xdot[k].name()])
    if len(pos) != 2 or len(model.inputs) != 2 or sorted(pos + vel) != list(range(x.numel())):
        raise ModelError(f"{model.name}: the inverse dynamics need two joints, states (q, qd) with "
                         f"der(q) = qd and two commands; states {[s.name for s in model.states]}, "
                         f"inputs {[v.name for v in model.inputs]}")
    return pos, vel


def _fold(expr: ca.SX, rule) -> ca.SX:
    """``expr`` rebuilt node by node, each node first offered to ``rule(op, deps)``
    (return a replacement SX, or None to keep the operation)."""
    memo: dict[int, ca.SX] = {}

    def visit(e: ca.SX) -> ca.SX:
        key = e.element_hash()
        if key in memo:
            return memo[key]
        if e.n_dep() == 0:
            out = e
        else:
            deps = [visit(e.dep(i)) for i in range(e.n_dep())]
            out = rule(e.op(), deps)
            if out is None:
                out = ca.SX.unary(e.op(), deps[0]) if len(deps) == 1 else ca.SX.binary(e.op(), *deps)
        memo[key] = out
        return out

    return ca.vertcat(*[visit(expr[k]) for k in range(expr.numel())])


def _constant(e: ca.SX) -> float | None:
    return float(ca.evalf(e)) if e.is_constant() else None


def _unsaturated(op: int, deps: list[ca.SX]):
    """Comparisons against an infinite limit, and branches on a decided condition, folded."""
    if op in (ca.OP_LT, ca.OP_LE):
        left, right = (_constant(d) for d in deps)
        if right == math.inf or left == -math.inf:
            return ca.SX(1.0)
        if left == math.inf or right == -math.inf:
            return ca.SX(0.0)
    if op == ca.OP_NOT and (c := _constant(deps[0])) is not None:
        return ca.SX(float(not c))
    if op == ca.OP_IF_ELSE_ZERO and (c := _constant(deps[0])) is not None:
        return deps[1] if c else ca.SX(0.0)
    return None


def _exact_sign(velocity: ca.SX):
    """The rule turning every ``tanh(a / velocity)`` into ``sign(a)`` (its limit, velocity -> 0+)."""
    def rule(op: int, deps: list[ca.SX]):
        if op == ca.OP_TANH and ca.depends_on(deps[0], velocity):
            return ca.sign(ca.substitute(deps[0], velocity, ca.SX(1.0)))
        return None
    return rule


def source_digest(model_dir: str | None = None) -> str:
    """SHA-256 (hex) of what :func:`derive` is computed from: the Modelica files (names and
    bytes), this module and the Modelica translation, and the versions of CasADi and pymoca."""
    from importlib.metadata import version

    root = modelica_dir() if model_dir is None else Path(model_dir)
    h = hashlib.sha256(f"casadi {ca.__version__}|pymoca {version('pymoca')}|".encode())
    files = sorted(p for p in root.rglob("*") if p.is_file() and (p.suffix == ".mo" or p.name == "package.order"))
    for path in files:
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    for path in (Path(__file__), Path(modelica_module.__file__)):
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def _to_record(dynamics: DerivedDynamics) -> dict:
    def bound(value: float):
        return None if math.isinf(value) else value

    return {"names": list(dynamics.names),
            "parameters": [{**asdict(v), "min": bound(v.min), "max": bound(v.max)} for v in dynamics.parameters],
            "smooth": dynamics.smooth.serialize(), "exact": dynamics.exact.serialize(),
            "initial": list(dynamics.initial)}


def _from_record(record: dict) -> DerivedDynamics:
    parameters = tuple(Variable(**{**v, "min": -math.inf if v["min"] is None else v["min"],
                                   "max": math.inf if v["max"] is None else v["max"]})
                       for v in record["parameters"])
    return DerivedDynamics(parameters=parameters, names=tuple(record["names"]),
                           smooth=ca.Function.deserialize(record["smooth"]),
                           exact=ca.Function.deserialize(record["exact"]), initial=tuple(record["initial"]))


@lru_cache(maxsize=4)
def derive(model_dir: str | None = None) -> DerivedDynamics:
    """The inverse dynamics of the Modelica package in ``model_dir`` (default: the shipped
    one), cached per process and on disk (:class:`pycontrol.cache.Cache`, kind
    ``dynamics``, keyed by :func:`source_digest`): a process that finds it there needs
    neither pymoca nor the derivation. Raises :class:`pycontrol.plant.modelica.ModelError`
    when the model does not have the structure the controllers need (two joints,
    ``der(q) = qd``, the variables of :data:`VARIABLES`, an inverse linear in the commands)."""
    cache = current()  # the caller's (pycontrol.cache.using), else the environment's
    key = source_digest(model_dir)
    try:
        with locked(cache, "dynamics", key):
            record = cache.get_json("dynamics", key)
            if record is not None:
                return _from_record(record)
            dynamics = _derive(model_dir)
            cache.put_json("dynamics", key, _to_record(dynamics), record={"modelica": str(model_dir or "shipped")})
            return dynamics
    except OSError:  # no cache folder here (read-only home): derive in memory
        return _derive(model_dir)


def _derive(model_dir: str | None) -> DerivedDynamics:
    """:func:`derive` without the caches."""
    model = load_model(model_dir)
    pos, vel = _joint_states(model)
    missing = [n for names in VARIABLES.values() for n in names if n not in model.algebraics]
    if missing or model.residual is None:
        raise ModelError(f"{model.name}: the controllers read {missing}, which the model does not have")
    q, qd, qdd = (ca.SX.sym(n, 2) for n in ("q", "qd", "qdd"))
    velocity = ca.SX.sym("v_reg")
    full = {v.name: ca.SX.sym(v.name) for v in model.parameters}
    x = ca.SX.zeros(len(model.states))
    xdot = ca.SX.zeros(len(model.states))
    for j in range(2):
        x[pos[j]], x[vel[j]] = q[j], qd[j]
        xdot[pos[j]], xdot[vel[j]] = qd[j], qdd[j]
    u = ca.SX.sym("u", 2)
    z = ca.SX.sym("z", len(model.algebraics))
    z_named = [ca.SX.sym(n) for n in model.algebraics]
    u_named = [ca.SX.sym(v.name) for v in model.inputs]
    given = dict(full)
    given.update({n: ca.SX(math.inf) for n in SATURATION_LIMITS})
    given[REGULARIZATION] = velocity
    p_given = ca.vertcat(*[given[v.name] for v in model.parameters])
    equations = model.residual(xdot, x, ca.vertcat(*z_named), ca.vertcat(*u_named), p_given)
    equations = _fold(equations, _unsaturated)
    solved = _eliminate(ca.vertsplit(equations), u_named + z_named, parametric=True)
    outputs = {"u": ca.vertcat(*[solved[s.name()] for s in u_named])}
    outputs.update({k: ca.vertcat(*[solved[n] for n in names]) for k, names in VARIABLES.items()})
    stacked = ca.vertcat(*outputs.values())
    if ca.depends_on(stacked, ca.vertcat(*z_named, *u_named)):
        raise ModelError(f"{model.name}: the inverse dynamics still depend on unknowns")
    names = tuple(n for n in model.declaration_order
                  if n in full and n != REGULARIZATION and ca.depends_on(stacked, full[n]))
    unused = [n for n in full if n not in names and n != REGULARIZATION and ca.depends_on(stacked, full[n])]
    if unused:
        raise ModelError(f"{model.name}: the inverse depends on {unused}, outside the declared order")
    p = ca.vertcat(*[full[n] for n in names])
    del u, z
    smooth = ca.Function("inverse_dynamics", [q, qd, qdd, p, velocity], list(outputs.values()),
                         ["q", "qd", "qdd", "p", "v"], list(OUTPUTS))
    exact_outputs = [_fold(e, _exact_sign(velocity)) for e in outputs.values()]
    if ca.depends_on(ca.vertcat(*exact_outputs), velocity):
        raise ModelError(f"{model.name}: {REGULARIZATION} is used beyond the Coulomb sign's tanh")
    exact = ca.Function("inverse_dynamics_exact_sign", [q, qd, qdd, p], exact_outputs,
                        ["q", "qd", "qdd", "p"], list(OUTPUTS))
    p_all = ca.SX.sym("p", len(model.parameters))
    x_all, u_all = ca.SX.sym("x", len(model.states)), ca.SX.sym("u", len(model.inputs))
    dynamic = ca.vertcat(model.ode(x_all, u_all, p_all), model.out(x_all, u_all, p_all))
    initial = tuple(v.name for k, v in enumerate(model.parameters)
                    if ca.depends_on(model.init(p_all), p_all[k]) and not ca.depends_on(dynamic, p_all[k]))
    return DerivedDynamics(parameters=model.parameters, names=names, smooth=smooth, exact=exact, initial=initial)


def _shipped() -> DerivedDynamics:
    return derive(None)


def default_parameters(modelica: str | None = None) -> dict[str, float]:
    """The Modelica declarations' defaults of every plant parameter (the paper's arm)."""
    return derive(modelica).defaults


def check_parameters(values: dict[str, float], *, where: str = "parameters",
                     modelica: str | None = None) -> dict[str, float]:
    """Return a complete, validated copy of ``values`` (the Modelica defaults fill the gaps;
    every plant parameter but :data:`REGULARIZATION`, :data:`SATURATION_LIMITS` and the
    initial state's).

    Every problem is reported at once, naming the key; bounds are the declarations'
    (``min``, ``max``, and ``> 0`` where the description says so).
    """
    dynamics = derive(modelica)
    declared = {v.name: v for v in dynamics.parameters}
    problems = []
    for key in values:
        if key in dynamics.initial:
            problems.append(f"{where}.{key}: sets the simulation's initial state, not the arm: not a model parameter")
        elif key in SATURATION_LIMITS:
            problems.append(f"{where}.{key}: the model is the arm below saturation; the torque limits are "
                            f"limits.tau_max (a scenario's) or the plant's")
        elif key == REGULARIZATION:
            problems.append(f"{where}.{key}: the model's Coulomb regularization is its sign_smoothing "
                            f"(nominal.sign_smoothing in a scenario), not a parameter")
        elif key not in declared:
            problems.append(f"{where}.{key}: unknown parameter{did_you_mean(key, declared)}; "
                            f"known: {', '.join(declared)}")
    merged = {k: v for k, v in dynamics.defaults.items()
              if k != REGULARIZATION and k not in dynamics.initial and k not in SATURATION_LIMITS}
    for key, value in values.items():
        if key not in merged:
            continue
        var = declared[key]
        try:
            value = float(value)
        except (TypeError, ValueError):
            problems.append(f"{where}.{key} = {value!r}: expected a number")
            continue
        if not math.isfinite(value):
            problems.append(f"{where}.{key} = {value!r}: expected a finite number")
        elif var.positive and value <= 0:
            problems.append(f"{where}.{key} = {value!r}: must be > 0")
        elif value < var.min:
            problems.append(f"{where}.{key} = {value!r}: must be >= {var.min:g}")
        elif value > var.max:
            problems.append(f"{where}.{key} = {value!r}: must be <= {var.max:g}")
        merged[key] = value
    if problems:
        raise ParameterError("\n".join(problems))
    return merged


#: Names of the inverse's parameter vector ``p`` for the shipped package.
PARAMETER_NAMES: tuple[str, ...] = _shipped().names


@dataclass(frozen=True)
class NominalModel:
    """The inverse dynamics for one parameter set.

    Parameters
    ----------
    parameters : name -> value, SI units, any parameter of the plant; missing names take
        the Modelica defaults (the paper's values).
    sign_smoothing : 0 for the paper's exact ``sgn`` in the Coulomb term, else the
        velocity [rad/s] of the ``tanh(qd / v)`` regularization (the plant's ``v_fric``).
    modelica : folder of the Modelica package the model is derived from; None: the shipped one.
    """

    parameters: dict[str, float] = field(default_factory=dict)
    sign_smoothing: float = 0.0
    modelica: str | None = None

    def __post_init__(self):
        object.__setattr__(self, "parameters", check_parameters(self.parameters, modelica=self.modelica))
        if not (math.isfinite(self.sign_smoothing) and self.sign_smoothing >= 0):
            raise ParameterError(f"sign_smoothing = {self.sign_smoothing!r}: must be >= 0")

    @property
    def dynamics(self) -> DerivedDynamics:
        return derive(self.modelica)

    @property
    def names(self) -> tuple[str, ...]:
        """Names of :attr:`p`, in order."""
        return self.dynamics.names

    @property
    def p(self) -> np.ndarray:
        """Parameter vector in :attr:`names` order, shape (n_p,)."""
        return np.array([self.parameters[k] for k in self.names])

    @cached_property
    def symbolic(self) -> ca.Function:
        """CasADi function ``(q, qd, qdd, p) -> (u, torque, interference, friction)``,
        each (2,); ``p`` is the parameter vector (:attr:`names`). For building larger problems."""
        dyn = self.dynamics
        if self.sign_smoothing == 0:
            return dyn.exact
        q, qd, qdd = (ca.SX.sym(n, 2) for n in ("q", "qd", "qdd"))
        p = ca.SX.sym("p", len(dyn.names))
        out = dyn.smooth(q, qd, qdd, p, self.sign_smoothing)
        return ca.Function("inverse_dynamics", [q, qd, qdd, p], list(out), ["q", "qd", "qdd", "p"], list(OUTPUTS))

    @cached_property
    def mass_matrix_function(self) -> ca.Function:
        """CasADi function ``(q, p) -> M(q)`` (2x2): d torque / d qdd, the links with
        reflected motor inertia."""
        q, qd, qdd = (ca.SX.sym(n, 2) for n in ("q", "qd", "qdd"))
        p = ca.SX.sym("p", len(self.names))
        torque = self.symbolic(q, qd, qdd, p)[1]
        mass = ca.substitute(ca.jacobian(torque, qdd), ca.vertcat(qd, qdd), ca.SX.zeros(4))
        return ca.Function("mass_matrix", [q, p], [mass], ["q", "p"], ["M"])

    def inverse(self, q, qd, qdd) -> dict[str, np.ndarray]:
        """Evaluate the inverse dynamics along a trajectory.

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
        return dict(zip(OUTPUTS, out))

    def mass_matrix(self, q) -> np.ndarray:
        """M(q), shape (2, 2), for one configuration q (2,) [rad]."""
        return np.asarray(self.mass_matrix_function(np.asarray(q, float), self.p))

    def own_inertia(self) -> np.ndarray:
        """``M_j``, shape (2,) [kg m^2]: d (torque_j - i_j) / d qdd_j, the inertia of eq. 12
        that the interference torque does not carry (checked to be the same in two
        configurations)."""
        q, qd, qdd = (ca.SX.sym(n, 2) for n in ("q", "qd", "qdd"))
        p = ca.SX.sym("p", len(self.names))
        _, torque, interference, _ = self.symbolic(q, qd, qdd, p)
        own = ca.Function("own_inertia", [q, p], [ca.diag(ca.jacobian(torque - interference, qdd))])
        values = [np.asarray(own(config, self.p)).ravel() for config in ([0.0, 0.0], [0.7, 1.9])]
        if not np.allclose(values[0], values[1], rtol=1e-12, atol=0):
            raise ModelError(f"the own inertia of the derived model depends on the configuration: {values}")
        return values[0]

    def linear_coefficients(self) -> np.ndarray:
        """Eq. 12 divided through by Kp Kv Kt: ``u = a_q q + a_qd qd + a_qdd qdd + a_i i + a_f f``.

        Returns the positive coefficients a, shape (2, 5), per joint in the order
        (q, qd, qdd, i, f): the ``a`` of the appendix's eq. A.4. Read off the derived
        inverse (derivatives in q, qd, qdd at rest), with ``a_i = a_f = 1 / (Kp Kv Kt)``
        the command per unit of torque.
        """
        p = self.parameters
        rows = []
        for j, m in zip((1, 2), self.own_inertia()):
            kp, kvkt = p[f"Kp{j}"], p[f"Kv{j}"] * p[f"Kt{j}"]
            rows.append([1.0, 1.0 / kp, m / (kp * kvkt), 1.0 / (kp * kvkt), 1.0 / (kp * kvkt)])
        return np.array(rows)


@lru_cache(maxsize=8)
def _path_coefficient_function(p: tuple[float, ...], modelica: str | None) -> ca.Function:
    """CasADi ``(q, dq, ddq) -> (A, B, V, C, M)`` of :func:`path_torque_coefficients` for
    the parameter vector ``p`` (embedded: fewer operations per point)."""
    model = NominalModel(modelica=modelica)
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
    ``sign_smoothing``: ``sgn(qd) = sgn(q')``). Derived from the model's inverse dynamics
    (derivatives in ``sddot`` and ``sdot``), so it always agrees with
    :meth:`NominalModel.inverse`. A Stribeck excess is not of this form: ``C`` then holds
    the friction at ``sdot = 1`` beyond the viscous term.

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
    out = _path_coefficient_function(tuple(model.p), model.modelica)(q.T, dq.T, ddq.T)  # column by column
    coefficients = {k: np.asarray(v).T for k, v in zip("ABVC", out[:4])}
    coefficients["M"] = np.asarray(out[4]).T.reshape(n, 2, 2).transpose(0, 2, 1)  # vec is column-major
    return coefficients
