"""Identification: the arm's physical parameters estimated from teaching patterns.

The controllers' model ([NominalModel][pycontrol.model.dynamics.NominalModel], derived from the
Modelica source) has the parameters of the physics: masses, centres of gravity, motor
inertias, gains, friction (viscous, Coulomb, Stribeck). Where a plant differs from the
model in these, the difference holds on every motion, so estimating them carries over the
whole workspace, which a network learned on local data cannot.

The estimate is nonlinear least squares on the teaching patterns' commands,
``min sum_k sum_j w_j^2 (u_j(q_k, qd_k, qdd_k; p) - u_kj)^2`` over the valid samples,
formulated with the model's CasADi functions (the inverse and its Jacobian in the
parameters, compiled: [pycontrol.kernels][pycontrol.kernels]) and solved by Gauss-Newton with a line
search. ``w_j`` is one over the RMS of joint j's command beyond its angle (``u - q``, what
the dynamics explain), so both joints weigh alike.

* Parameterization: ``p_i = p0_i exp(theta_i)`` for a parameter whose start value is
  positive (positive, scale-free: ``theta`` is a relative change), ``p_i = s_i theta_i``
  for one that starts at zero (a Stribeck excess; ``s_i`` the typical size of parameters
  of its unit). Bounds are the Modelica declarations' (``min``, ``max``); the geometry
  (``FIXED``: link lengths, gear ratios) is taken as known.
* What the data determine (the base parameters, as in Gautier & Khalil's method): the SVD
  of the weighted Jacobian ``J = dr/dtheta`` at the estimate. A direction ``v_k`` of
  singular value ``s_k`` is determined when its standard error ``sigma / s_k`` is below
  ``DETERMINED`` (``sigma`` the residual's RMS). QR with column pivoting of those
  directions then picks one parameter per direction (the base set); the others are held
  at their start values, named, with the reason, and the fit is repeated over the base set.
  The quantities to judge an identification by are the model's command coefficients
  ([coefficients][pycontrol.learning.identify.coefficients]: inertias, damping, Coulomb and static friction, each over the
  servo gain), functions of the parameters that any equivalent parameter set shares: a
  coefficient is determined when its gradient lies in the span of the determined directions.
* Standard errors from ``sigma^2 (J^T J)^-1`` over the base set; the condition number is
  ``s_max / s_min`` of the base set's scaled Jacobian.

The result is an artifact ([IdentifiedModel][pycontrol.learning.identify.IdentifiedModel]): values, uncertainties, what was
held and why, and the digest of the data it came from.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from pycontrol.errors import ContourError
from pycontrol.learning.artifact import Artifact
from pycontrol.model.dynamics import VARIABLES, NominalModel, check_parameters

#: Parameters taken as known: the link lengths (the kinematics, measured) and the gear
#: ratios (nameplate values; only ``k^2 JM`` enters the dynamics).
FIXED = ("l1", "l2", "k1", "k2")
#: Largest standard error of a direction of ``theta`` (relative) for the data to determine it.
DETERMINED = 2e-3
FORMAT = "pycontrol.identified/1"
#: The estimators ([method][IdentifiedModel.method]).
METHODS = ("equation_error", "output_error")
#: Directions the Gauss-Newton steps may move along, relative to the largest singular value
#: (the steps are minimum-norm: the others stay where they started).
ITERATION_RCOND = 1e-6
#: A positive parameter in additive coordinates stays above this fraction of its start's
#: magnitude (the declared range's open end at zero).
POSITIVE_FLOOR = 1e-3
#: RMS of the weighted command residual [1] below which the fit stops: rounding (the
#: command's part beyond the angle is O(1) after weighting, the angle itself O(1) rad).
ROUNDING = 1e-13
#: How far a parameter may move, in e-folds of its start value.
LOG_RANGE = 20.0


class IdentificationError(ContourError):
    """The data cannot support an identification, or a file is not an identified model."""


@lru_cache(maxsize=8)
def _jacobian_function(smoothing: float, modelica: str | None, n_p: int) -> ca.Function:
    """``(q, qd, qdd, p) -> (u (2,), du1/dp (n_p,), du2/dp (n_p,))`` of the model."""
    model = NominalModel(sign_smoothing=smoothing, modelica=modelica)
    q, qd, qdd, p = ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("qdd", 2), ca.SX.sym("p", n_p)
    u = model.symbolic(q, qd, qdd, p)[0]
    jac = ca.jacobian(u, p)
    return ca.Function(f"identification_rows_s{repr(smoothing).replace('.', 'p').replace('-', 'm')}",
                       [q, qd, qdd, p], [u, jac[0, :].T, jac[1, :].T])


def _evaluate(model: NominalModel, patterns, p: np.ndarray):
    from pycontrol.kernels import evaluate_rows

    f = _jacobian_function(model.sign_smoothing, model.modelica, len(model.names))
    u, j1, j2 = evaluate_rows(f, [patterns.q, patterns.qd, patterns.qdd], p)
    return u, np.stack([j1, j2], axis=1)  # (N, 2), (N, 2, n_p)


def scaled_jacobian(model: NominalModel, q, qd, qdd, *, fixed=FIXED) -> tuple[list[str], np.ndarray]:
    """The identification's Jacobian along a motion: ``(names, J)``, ``J`` (2 N, n) the
    derivatives of the command (both joints, each weighed by one over the RMS of its
    command beyond its angle on this motion) in the free parameters' ``theta`` (see the
    module docstring) at ``model``'s parameters. ``J^T J`` is the motion's information
    matrix: what an excitation design maximizes (its log-determinant, its conditioning)."""
    names = [n for n in model.names if n not in fixed]
    coords = _Coordinates(model, names)
    q, qd, qdd = (np.atleast_2d(np.asarray(a, float)) for a in (q, qd, qdd))
    u, jac = _evaluate(model, _Motion(q, qd, qdd), model.p)
    weights = 1.0 / np.maximum(np.sqrt(np.mean((u - q) ** 2, axis=0)), 1e-300)
    jt = jac[:, :, coords.index] * coords.dp_dtheta(model.p)[None, None, :] * weights[None, :, None]
    return names, jt.reshape(-1, len(names))


@dataclass(frozen=True)
class _Motion:
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


def data_digest(patterns) -> str:
    """SHA-256 of the patterns' arrays (what an identification was computed from)."""
    h = hashlib.sha256()
    for name in ("t", "q", "qd", "qdd", "u", "valid"):
        a = np.ascontiguousarray(getattr(patterns, name))
        h.update(name.encode() + str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest()


def reversals(patterns) -> np.ndarray:
    """Velocity reversals per joint (2,): sign changes of qd among the valid samples."""
    out = []
    for j in range(2):
        v = patterns.qd[patterns.valid[:, j], j]
        s = np.sign(v[v != 0])
        out.append(int(np.count_nonzero(s[1:] != s[:-1])))
    return np.array(out)


@dataclass(frozen=True)
class IdentifiedModel(Artifact):
    """An identified parameter set (see the module docstring).

    Attributes
    ----------
    parameters : every model parameter, identified or held, SI units.
    start : the values the identification started from (the nominal model).
    sign_smoothing : the model's Coulomb regularization [rad/s] (0: exact sgn).
    base : the parameters the data determined (one per determined direction).
    standard_errors : name -> standard error [SI] of each base parameter.
    held : name -> why it was held at its start value.
    determined : name -> standard error [rad per unit] of each model coefficient
        ([coefficients][pycontrol.learning.identify.coefficients]) the data determine.
    scales : name -> ``s_i`` of the additive parameters (those that started at zero).
    condition : condition number of the base set's scaled Jacobian.
    residual_rms : per joint, the RMS command residual before and after [rad].
    data : SHA-256 of the teaching patterns ([data_digest][pycontrol.learning.identify.data_digest]), and their count.
    metadata : JSON-ready: what it was computed from.
    method : "equation_error" (the command fitted on filtered, differentiated angles) or
        "output_error" (the simulated angles fitted to the measured ones,
        [pycontrol.learning.output_error][pycontrol.learning.output_error]).
    trust : lines saying what to trust it for: the noise level, the residual against it,
        what was left out (output error).
    """

    FORMAT = FORMAT
    KIND = "identified model"

    parameters: dict
    start: dict
    sign_smoothing: float = 0.0
    base: tuple = ()
    standard_errors: dict = field(default_factory=dict)
    held: dict = field(default_factory=dict)
    determined: dict = field(default_factory=dict)
    scales: dict = field(default_factory=dict)
    condition: float = 1.0
    residual_rms: dict = field(default_factory=dict)
    data: dict = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    method: str = "equation_error"
    trust: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "parameters", check_parameters(self.parameters, where="identified parameters"))
        object.__setattr__(self, "start", check_parameters(self.start, where="start parameters"))
        object.__setattr__(self, "base", tuple(self.base))
        object.__setattr__(self, "trust", tuple(self.trust))
        if self.method not in METHODS:
            raise IdentificationError(f"method = {self.method!r}: one of {', '.join(METHODS)}")

    @property
    def model(self) -> NominalModel:
        """The nominal model with the identified parameters."""
        return NominalModel(self.parameters, sign_smoothing=self.sign_smoothing)

    def coefficients(self, values: dict | None = None) -> dict[str, float]:
        """The model's coefficients ([coefficients][pycontrol.learning.identify.coefficients]) for ``values`` (name -> value, any
        subset of the parameters; default: the identified ones)."""
        return coefficients(NominalModel({**self.start, **(values or self.parameters)},
                                         sign_smoothing=self.sign_smoothing))

    def to_dict(self) -> dict:
        return {"format": FORMAT, "parameters": dict(sorted(self.parameters.items())),
                "start": dict(sorted(self.start.items())), "sign_smoothing": self.sign_smoothing,
                "base": list(self.base), "standard_errors": dict(sorted(self.standard_errors.items())),
                "held": dict(sorted(self.held.items())), "determined": dict(sorted(self.determined.items())),
                "scales": dict(sorted(self.scales.items())), "condition": self.condition,
                "residual_rms": self.residual_rms, "data": self.data, "metadata": self.metadata,
                "method": self.method, "trust": list(self.trust)}

    @classmethod
    def from_dict(cls, data: dict, *, where: str = "identified model") -> "IdentifiedModel":
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise IdentificationError(f"{where}: not an {cls.KIND} ({FORMAT})")
        try:
            return cls(**{k: data[k] for k in ("parameters", "start", "sign_smoothing", "base", "standard_errors",
                                                "held", "determined", "scales", "condition", "residual_rms",
                                                "data")}, metadata=data.get("metadata", {}),
                       method=data.get("method", "equation_error"), trust=data.get("trust", ()))
        except ContourError as exc:
            raise IdentificationError(f"{where}: {exc}") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise IdentificationError(f"{where}: malformed {cls.KIND}: {exc!r}") from None

    def report(self) -> list[str]:
        """Readable lines: the method, the base parameters with their standard errors, what
        was held, the coefficients, and what to trust it for."""
        if self.method == "output_error":
            lines = [f"identified by output error (the simulated angles fitted to the measured ones) from "
                     f"{self.data.get('samples', '?')} samples of {len(self.data.get('logs', []))} log(s): "
                     f"condition number {self.condition:.3g}"]
        else:
            lines = [f"identified by equation error from {self.data.get('patterns', '?')} patterns: condition "
                     f"number {self.condition:.3g}, command residual RMS {self.residual_rms.get('before')} -> "
                     f"{self.residual_rms.get('after')} rad"]
        for name in self.base:
            lines.append(f"  {name:>8} = {self.parameters[name]:.6g} +- {self.standard_errors[name]:.2g} "
                         f"(start {self.start[name]:.6g})")
        lines += [f"  {name:>8} held at {self.start[name]:.6g}: {why}" for name, why in self.held.items()]
        values = self.coefficients()
        lines += [f"  coefficient {name} = {values[name]:.6g} +- {error:.2g}" for name, error in self.determined.items()]
        return lines + [f"  {line}" for line in self.trust]


class _Coordinates:
    """``theta <-> p`` for the free parameters (see the module docstring).

    Parameters
    ----------
    model : NominalModel
        Its parameters are the start (``theta = 0``, or 1 for an additive one).
    free : list of str
        The parameters ``theta`` moves.
    linear : bool
        Every parameter additive (``p = scale theta``, the scale its start's magnitude):
        no barrier near zero, where a logarithmic coordinate stalls a fit whose path
        passes close to it (output error: plant A's ``JM2`` drawn to 1e-16 while the
        coupling inertias stayed 10 % off). The declared ranges are bounds on ``theta``
        (``theta_bounds``), a
        positive parameter's lower one ``POSITIVE_FLOOR`` of its scale. Default:
        logarithmic for positive starts, clamped to the declared ranges.
    """

    def __init__(self, model: NominalModel, free: list[str], *, linear: bool = False):
        from pycontrol.model.dynamics import derive

        self.names, self.free = list(model.names), list(free)
        self.start = model.p.copy()
        declared = {v.name: v for v in derive(model.modelica).parameters}
        self.index = [self.names.index(n) for n in self.free]
        units = {n: declared[n].unit for n in self.names}
        self.additive = {}
        for n in self.free:
            start = self.start[self.names.index(n)]
            if start > 0 and linear:
                self.additive[n] = float(start)
            elif start <= 0:
                same = [abs(self.start[k]) for k, m in enumerate(self.names) if units[m] == units[n]
                        and self.start[k] > 0]
                self.additive[n] = float(np.median(same)) if same else 1.0
        self.low = np.array([declared[n].min for n in self.free])
        self.high = np.array([declared[n].max for n in self.free])
        if linear:
            self.low = np.array([max(low, POSITIVE_FLOOR * self.additive[n]) if declared[n].positive else low
                                 for n, low in zip(self.free, self.low)])

    def theta_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) (n,) of ``theta``: the declared ranges for additive coordinates,
        unbounded for logarithmic ones (their ``p`` is clamped instead)."""
        scale = np.array([self.additive.get(n, math.nan) for n in self.free])
        additive = np.isfinite(scale)
        low = np.where(additive, self.low / np.where(additive, scale, 1.0), -math.inf)
        high = np.where(additive, self.high / np.where(additive, scale, 1.0), math.inf)
        return low, high

    def p(self, theta: np.ndarray) -> np.ndarray:
        p = self.start.copy()
        for k, (n, i) in enumerate(zip(self.free, self.index)):
            p[i] = (self.additive[n] * theta[k] if n in self.additive
                    else self.start[i] * math.exp(min(max(theta[k], -LOG_RANGE), LOG_RANGE)))
            p[i] = min(max(p[i], self.low[k]), self.high[k])
        return p

    def dp_dtheta(self, p: np.ndarray) -> np.ndarray:
        return np.array([self.additive[n] if n in self.additive else p[i] for n, i in zip(self.free, self.index)])


def _singular(jac: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Singular values and right singular vectors of a tall matrix, through its QR."""
    r = np.linalg.qr(jac, mode="r")
    _, s, vt = np.linalg.svd(r)
    return s, vt


def _residual(model, patterns, coords: _Coordinates, theta, weights):
    """The weighted command residual on the valid samples (M,) and its Jacobian (M, n_theta)."""
    p = coords.p(theta)
    u, jac = _evaluate(model, patterns, p)
    valid = patterns.valid
    r = ((u - patterns.u) * weights)[valid]
    jt = (jac[:, :, coords.index] * coords.dp_dtheta(p)[None, None, :] * weights[None, :, None])[valid]
    return r, jt


def _gauss_newton(model, patterns, coords: _Coordinates, theta, weights, *, truncate: bool, iterations: int = 60):
    """Minimize the weighted command residual over ``theta``; returns (theta, r, J)."""
    def residual(theta):
        return _residual(model, patterns, coords, theta, weights)

    r, jac = residual(theta)
    damping = 1e-3  # Levenberg-Marquardt, relative to the largest eigenvalue
    for _ in range(iterations):
        cost = float(r @ r)
        # the normal equations' eigenvectors are J's right singular vectors (s^2 = eigenvalue):
        # a Gram matrix of n_theta columns costs far less than an SVD of the (M, n) Jacobian
        eigenvalues, vectors = np.linalg.eigh(jac.T @ jac)
        rcond = ITERATION_RCOND if truncate else 1e-7
        keep = eigenvalues > eigenvalues[-1] * rcond ** 2
        if not np.any(keep):
            break
        gradient = vectors[:, keep].T @ (jac.T @ r)
        improved = False
        for _ in range(30):
            step = -(vectors[:, keep] @ (gradient / (eigenvalues[keep] + damping * eigenvalues[-1])))
            trial = theta + step
            r_new, jac_new = residual(trial)
            if float(r_new @ r_new) < cost:
                theta, r, jac, improved = trial, r_new, jac_new, True
                damping = max(damping / 10, 1e-15)
                break
            damping *= 10
        if not improved or float(np.abs(step).max()) < 1e-12 or cost - float(r @ r) < 1e-14 * cost:
            break
        if float(r @ r) <= ROUNDING ** 2 * len(r):  # the weighted residual is down to rounding
            break
    return theta, r, jac


def _away_from_reversals(patterns, min_speed: float):
    """The patterns with the samples where a joint's speed is below ``min_speed`` marked
    invalid for that joint."""
    valid = np.asarray(patterns.valid, bool) & (np.abs(patterns.qd) >= min_speed)
    return type(patterns)(patterns.t, patterns.q, patterns.qd, patterns.qdd, patterns.u, valid, source=patterns.source)


def identify(model: NominalModel, patterns, *, fixed=FIXED, min_speed: float | None = None,
             metadata: dict | None = None) -> IdentifiedModel:
    """Estimate ``model``'s parameters from teaching patterns of the actual plant (see
    ``_identify`` for the parameters). BLAS runs on one thread: the products here are
    of 20 columns, and a second thread on a shared core only waits."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return _identify(model, patterns, fixed=fixed, min_speed=min_speed, metadata=metadata)


def _identify(model: NominalModel, patterns, *, fixed=FIXED, min_speed: float | None = None,
              metadata: dict | None = None) -> IdentifiedModel:
    """Estimate ``model``'s parameters from teaching patterns of the actual plant.

    Parameters
    ----------
    model : the start (the nominal model); its parameters not in ``fixed`` are estimated.
    patterns : [TeachingPatterns][pycontrol.learning.patterns.TeachingPatterns] (``u`` the applied command,
        ``valid`` False where a joint saturated).
    fixed : parameters taken as known.
    min_speed : samples where a joint turns slower than this [rad/s] are left out for that
        joint. There the Coulomb sign turns, and the command depends on the speed as steeply
        as ``mu / v_fric``: a small error in a measured speed (a filtered log) becomes a large
        command error. Default: twice the model's regularization velocity (1e-3 rad/s for
        an exact-sign model), below the speeds where the Stribeck excess shows.


    Returns
    -------
    IdentifiedModel
        See the module docstring.
    """
    if min_speed is None:
        min_speed = 2 * (model.sign_smoothing or 5e-4)
    patterns = _away_from_reversals(patterns, min_speed)
    valid = patterns.valid
    counts = valid.sum(axis=0)
    if counts.max() < 10:
        raise IdentificationError(f"identification needs at least 10 valid patterns of a joint, got "
                                  f"{counts.tolist()} ({patterns.source or 'unnamed patterns'})")
    beyond = patterns.u - patterns.q
    weights = np.array([1.0 / max(float(np.sqrt(np.mean(beyond[valid[:, j], j] ** 2))), 1e-300) if counts[j]
                        else 0.0 for j in range(2)])
    free = [n for n in model.names if n not in fixed]
    coords = _Coordinates(model, free)
    theta0 = np.zeros(len(free))
    before, _ = _evaluate(model, patterns, model.p)
    theta, r, jac = _gauss_newton(model, patterns, coords, theta0, weights, truncate=True)
    # the base set: one parameter per determined direction (QR with column pivoting)
    from scipy.linalg import qr

    s, vt = _singular(jac)
    sigma = math.sqrt(float(r @ r) / max(len(r) - len(free), 1))
    rank = int(np.count_nonzero(s > max(s[0] * 1e-10, sigma / DETERMINED)))
    _, _, pivots = qr(vt[:rank], pivoting=True)
    base = sorted(pivots[:rank].tolist())
    base_names = [free[k] for k in base]
    if not base_names:
        raise IdentificationError(f"the data determine no parameter above their noise ({int(counts.sum())} valid "
                                  f"samples of {patterns.source or 'unnamed patterns'}): give a longer or livelier "
                                  "log, below the torque limits")
    # held parameters start again from their start values; refit the base set alone
    sub = _Coordinates(model, base_names)
    theta_b = np.array([theta[free.index(n)] for n in base_names])
    theta_b, r, jac_b = _gauss_newton(model, patterns, sub, theta_b, weights, truncate=False)
    s_b, vt_b = _singular(jac_b)
    sigma = math.sqrt(float(r @ r) / max(len(r) - len(base_names), 1))
    cov = (vt_b.T / s_b ** 2) @ vt_b * sigma ** 2
    p = sub.p(theta_b)
    derivative = sub.dp_dtheta(p)
    errors = {n: float(math.sqrt(max(cov[k, k], 0.0)) * derivative[k]) for k, n in enumerate(base_names)}
    values = dict(model.parameters)
    values.update({n: float(p[model.names.index(n)]) for n in base_names})
    # the determined directions at the estimate, in all free parameters
    theta_all = np.array([math.log(values[n] / coords.start[coords.names.index(n)]) if n not in coords.additive
                          else values[n] / coords.additive[n] for n in free])
    _, jac = _residual(model, patterns, coords, theta_all, weights)
    s, vt = _singular(jac)
    rank = int(np.count_nonzero(s > max(s[0] * 1e-10, sigma / DETERMINED)))
    determined = _determined_coefficients(model, values, free, vt[:rank], sub, base_names, cov)
    after, _ = _evaluate(model, patterns, p)
    held = _held_reasons(model, patterns, [n for n in free if n not in base_names], vt[:rank], free, base_names)
    result = IdentifiedModel(
        parameters=values, start=dict(model.parameters), sign_smoothing=model.sign_smoothing, base=base_names,
        standard_errors=errors, held=held, determined=determined,
        scales=dict(coords.additive),
        condition=float(s_b[0] / s_b[-1]) if len(s_b) else 1.0,
        residual_rms={key: [float(np.sqrt(np.mean((u - patterns.u)[valid[:, j], j] ** 2))) if counts[j] else None
                            for j in range(2)] for key, u in (("before", before), ("after", after))},
        data={"sha256": data_digest(patterns), "patterns": int(len(patterns.t)), "source": patterns.source},
        metadata=dict(metadata or {}))
    return result


#: Reference speeds of [coefficients][pycontrol.learning.identify.coefficients] [rad/s]: a fast one (beyond the Stribeck
#: region) and a slow one (inside it, above the Coulomb regularization of 1e-3 rad/s).
FAST, SLOW = 1.0, 0.005


@lru_cache(maxsize=8)
def _coefficient_function(smoothing: float, modelica: str | None, n_p: int) -> tuple[ca.Function, tuple[str, ...]]:
    model = NominalModel(sign_smoothing=smoothing, modelica=modelica)
    p = ca.SX.sym("p", n_p)
    q, qd, qdd = ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("qdd", 2)
    u = model.symbolic(q, qd, qdd, p)[0]
    at = lambda e, qv, qdv: ca.substitute(e, ca.vertcat(q, qd, qdd), ca.DM([*qv, *qdv, 0, 0]))  # noqa: E731
    names, values = [], []
    for j in range(2):
        for q2, tag in ((0.0, "0"), (math.pi / 2, "pi/2")):  # [rad]
            for k in range(2):
                names.append(f"inertia{j + 1}{k + 1}@q2={tag}")
                values.append(at(ca.jacobian(u[j], qdd[k]), (0.0, q2), (0.0, 0.0)))
        other = 1 - j
        names.append(f"centrifugal{j + 1}")
        values.append(at(ca.hessian(u[j], qd[other])[0] / 2, (0.0, math.pi / 2), (0.0, 0.0)))
        fast = [0.0, 0.0]
        fast[j] = FAST
        slow = [0.0, 0.0]
        slow[j] = SLOW
        neg = lambda v: [-x for x in v]  # noqa: E731
        slope = at(ca.jacobian(u[j], qd[j]), (0.0, math.pi / 2), fast)
        names += [f"damping{j + 1}", f"coulomb{j + 1}", f"static{j + 1}"]
        values += [slope, (at(u[j], (0.0, math.pi / 2), fast) - at(u[j], (0.0, math.pi / 2), neg(fast))) / 2
                   - FAST * slope,
                   (at(u[j], (0.0, math.pi / 2), slow) - at(u[j], (0.0, math.pi / 2), neg(slow))) / 2]
    c = ca.vertcat(*values)
    return ca.Function("model_coefficients", [p], [c, ca.jacobian(c, p)]), tuple(names)


def coefficients(model: NominalModel) -> dict[str, float]:
    """The model's command coefficients, physical quantities the identification can be
    judged by whatever the parameterization (each a function of the parameters; two
    parameter sets with the same coefficients give the same command):

    * ``inertiaJK@q2=0``, ``@q2=pi/2``: d u_J / d qdd_K at rest, arm stretched and bent
      (the own and coupled inertias over the servo gain ``Kp Kv Kt``) [rad s^2/rad];
    * ``centrifugalJ``: d^2 u_J / d qd_K^2 / 2 of the other joint's speed at q2 = pi/2 rad;
    * ``dampingJ``: d u_J / d qd_J at ``FAST`` (``1/Kp + D / (Kp Kv Kt)``);
    * ``coulombJ``: the command's odd part at ``FAST`` beyond that slope (the Coulomb
      level over the gain); ``staticJ``: its odd part at ``SLOW`` (with the Stribeck excess).
    """
    f, names = _coefficient_function(model.sign_smoothing, model.modelica, len(model.names))
    return dict(zip(names, np.asarray(f(model.p)[0]).ravel().tolist()))


def _determined_coefficients(model, values, free, directions, coords, base, cov, *,
                             direction_coords=None) -> dict[str, float]:
    """Coefficient name -> standard error, for the coefficients whose gradient (in the free
    parameters' theta of ``direction_coords``, default ``coords``) lies in the span of the
    determined ``directions``; the error from ``cov``, the base parameters' covariance in
    ``coords``' theta."""
    fitted = NominalModel({**model.parameters, **values}, sign_smoothing=model.sign_smoothing)
    f, names = _coefficient_function(model.sign_smoothing, model.modelica, len(model.names))
    jac = np.asarray(f(fitted.p)[1])

    def scales(c, which):
        return np.array([c.additive.get(n, fitted.p[model.names.index(n)]) for n in which])
    index = [model.names.index(n) for n in free]
    grad = jac[:, index] * scales(direction_coords or coords, free)[None, :]
    grad_base = jac[:, [model.names.index(n) for n in base]] * scales(coords, base)[None, :]
    out = {}
    for k, name in enumerate(names):
        g = grad[k]
        norm = float(np.linalg.norm(g))
        if norm == 0:
            continue
        outside = g - directions.T @ (directions @ g) if len(directions) else g
        if np.linalg.norm(outside) <= 1e-2 * norm:
            gb = grad_base[k]
            out[name] = float(math.sqrt(max(gb @ cov @ gb, 0.0)))
    return out


def _friction_parameters(model: NominalModel) -> dict[str, int]:
    """Parameter name -> joint (0, 1) whose friction torque depends on it."""
    q, qd, qdd = (ca.SX.sym(n, 2) for n in ("q", "qd", "qdd"))
    p = ca.SX.sym("p", len(model.names))
    friction = model.symbolic(q, qd, qdd, p)[3]
    out = {}
    for j in range(2):
        for i, name in enumerate(model.names):
            if ca.depends_on(friction[j], p[i]) and name not in out:
                out[name] = j
    return out


def _held_reasons(model, patterns, held: list[str], directions: np.ndarray, free: list[str],
                  base: list[str]) -> dict[str, str]:
    """Why each held parameter was not determined, naming what the data lack."""
    turns = reversals(patterns)
    friction = _friction_parameters(model)
    assert len(VARIABLES["friction"]) == 2
    out = {}
    for name in held:
        i = free.index(name)
        share = float(np.linalg.norm(directions[:, i])) if len(directions) else 0.0
        partners = []
        if share >= 1e-3:  # its determined part in terms of the base parameters
            columns = directions[:, [free.index(b) for b in base]]
            c = np.linalg.lstsq(columns, directions[:, i], rcond=None)[0]
            partners = [b for b, ck in zip(base, c) if abs(ck) > 0.05 * np.abs(c).max()]
        if share < 1e-3:
            if name in friction and turns[friction[name]] < 2:
                out[name] = (f"joint {friction[name] + 1} reverses its velocity {turns[friction[name]]} time(s) in "
                             f"the data: a motion with velocity reversals of that joint determines it")
            else:  # (said against the data: how fast and hard the joints moved)
                rows = patterns.valid.all(axis=1)
                speed = np.abs(patterns.qd[rows]).max(axis=0) if rows.any() else np.zeros(2)
                accel = np.abs(patterns.qdd[rows]).max(axis=0) if rows.any() else np.zeros(2)
                out[name] = ("changing it alone changes the command too little along these motions to determine it "
                             f"(joint speeds up to {speed[0]:.2g}, {speed[1]:.2g} rad/s, accelerations up to "
                             f"{accel[0]:.2g}, {accel[1]:.2g} rad/s2): faster or harder motions determine it")
        else:
            out[name] = (f"the data determine it only together with {', '.join(partners) or 'other parameters'}; "
                         f"those carry the combination")
    return out
