"""Teaching patterns and training of the Gaussian network (paper III.3, IV.2).

Teaching patterns, as the paper: drive the plant with a network (initially the untrained
one) along the training trajectory and record the plant's actual ``q, qd, qdd`` (FMU
outputs) and the applied command ``u``; the network inputs ``i, f`` are computed from
the *actual* motion with the nominal model (:func:`learn`). The FMU reports ``qdd`` under
the command in force, so every pattern is an exact sample of the plant's inverse
dynamics. Patterns are taken in the middle of each hold (the plant is sampled at dt/2):
there the held command equals the continuous command to O(dt^2) under either hold rule
(:mod:`pycontrol.control.controllers`), whereas at the hold instants the actual
acceleration carries the hold's ripple (~0.03 rad/s^2 on the Table 1 circle, as large as
the circle's own qdd), an offset along the qdd input that the network then had to
extrapolate across (measured: 1e-6 rad of command error on the circle instead of 2e-8).
Samples where a joint's torque is saturated are not inverse samples of that joint and
are dropped for it.

Two fits, one interface (:func:`fit`):

* ``method="lm"`` (default): batch Levenberg-Marquardt in trust-region form
  (:func:`scipy.optimize.least_squares` ``method="trf", tr_solver="exact"``: without
  bounds each step is the damped Gauss-Newton step whose Levenberg-Marquardt parameter
  fits the trust region, solved through an SVD of the scaled Jacobian) with CasADi's exact
  Jacobian of the residuals (evaluated through CasADi's buffer interface straight into
  NumPy arrays). Not MINPACK (``method="lm"`` of scipy): it converged about twice as fast
  here but scipy 1.17's MINPACK returned different steps for identical residuals and
  Jacobians depending on the process's earlier history (seen in a trace of the calls), so
  trained networks were not reproducible; this fit is, for a given number of BLAS threads;
* ``method="backprop"``: the paper's per-pattern gradient descent on ``e^2 / 2``
  (learning rate 0.001) in the paper's own parameters, epoch after epoch until the RMS
  error changes by less than ``rtol`` per epoch; the per-pattern loop runs inside CasADi
  (``Function.fold``). ``bench/training.py`` compares the two.

Conditioning (the deliberate treatment): in the paper's parameters ``(mu, sigma, h, w)``
the fit is singular by construction (scaling ``sigma_t`` together with row and column t
of ``h`` leaves eq. 16 unchanged), the appendix's huge neutral sigma leaves the neutral
means, deviations and cross terms nearly invisible, and the patterns lie on one curve in
the 5-D input space: the column-scaled Jacobian has condition ~1e17 (numerically
singular) in every layout we tried. A free fit of all 26 numbers per unit ends with
negative sigma and indefinite h (this module raises :class:`TrainingError` then).
What we do, each part measured:

1. Scaled coordinates ``z~ = z / Z_max`` and, per unit, ``theta = [mu~ (n), vech(L), w]``
   with the precision ``P~ = L L^T``, ``d = |L^T (z~ - mu~)|^2`` ("cholesky"): 21 numbers
   per unit, no redundancy, h positive semi-definite by construction. Back in the
   paper's form ``sigma_t = Z_max,t / sqrt(P~_tt)`` and ``h = diag(sigma~) P~ diag(sigma~)``,
   a correlation matrix (unit diagonal).
2. A ridge toward the starting network, ``ridge * sum(((theta - theta0) / scale)^2)``
   added to the mean squared error (:data:`DEFAULT_RIDGE`): the directions the patterns
   do not see stay where the appendix put them. This is what makes the fit work.
3. Staged ("staged", the default): first only each unit's own element (its mean and
   precision, and its weight: "additive", 3 numbers per unit, the network stays a sum of
   one-input sub-networks), then all 21 from there, the ridge now holding the additive
   solution.

Measured with ideal patterns (plant = nominal model, 5001 patterns on the training
curve), RMS command error [rad] per joint on the training curve / on the circle:

=========================  ====================  =====================
parameterization           ridge 0               ridge 1e-14
=========================  ====================  =====================
paper (26 per unit)        invalid network       1e-9 / 1.4e-7
cholesky (21)              3e-5 / 3e-5           4e-10 / 4e-7
additive (3)               7e-7 / 1.5e-6         4e-9 / 1.4e-7
staged (3, then 21)        7e-7 / 1.5e-6         1e-9 / 1.1e-7
=========================  ====================  =====================

On the plant (``pycontrol table1``, Cartesian E_rms on the circle): the staged fit is
best on Table 1's circles (case 1 / 2 / 3: 1.1e-5 / 1.4e-5 / 7.3e-5 mm, against 2.6e-5 /
1.5e-4 / 1.1e-4 mm fitting all 21 at once, ``gnn_fc_cholesky``); on the plant the nominal
model gets wrong (mismatch case, nominal inverse 0.346 mm) the additive network cannot
hold the Stribeck friction near zero speed (0.035 mm), the staged fit gets 0.033 mm (it
measured 0.008-0.023 mm with other hold rules and solvers: sensitive there) and the
all-at-once fit 0.0041 mm. The staged fit stays the default for the paper's cases; for a
plant far from its nominal model the all-at-once fit is the better choice.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.optimize import least_squares

from pycontrol.errors import ContourError
from pycontrol.learning.network import GaussianNetwork, GnnError, JointNetwork

PARAMETERIZATIONS = ("staged", "additive", "cholesky", "diagonal", "paper")
METHODS = ("lm", "backprop")
#: Default ridge weight [rad^2]: a unit change of a scaled parameter costs as much as an
#: RMS command error of sqrt(ridge) = 1e-7 rad (see :func:`fit`).
DEFAULT_RIDGE = 1e-14
#: Patterns per joint a fit uses at most (evenly thinned in time): the patterns of a
#: smooth trajectory sampled at 1 ms are highly redundant.
DEFAULT_MAX_PATTERNS = 2000
#: A fit needs at least this many patterns per fitted parameter of a joint.
MIN_PATTERNS_PER_PARAMETER = 2
#: Backpropagation is declared diverging when its RMS exceeds this multiple of the start.
DIVERGENCE_FACTOR = 10.0


class TrainingError(ContourError):
    """Teaching patterns are unusable or a fit failed (diverged, too few patterns, NaN)."""


@dataclass(frozen=True)
class TeachingPatterns:
    """Input/output samples of the actual plant.

    Attributes
    ----------
    t : (N,) [s] sample times (for reference only).
    q, qd, qdd : (N, 2) actual motion [rad], [rad/s], [rad/s^2].
    u : (N, 2) [rad] the command applied at each sample.
    valid : (N, 2) bool, True where sample k is an inverse-dynamics sample of joint j;
        False where that joint's torque was saturated (the command then does not
        determine the motion). Default: all True.
    source : where they come from (free text).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    u: np.ndarray
    valid: np.ndarray | None = None
    source: str = ""

    def __post_init__(self):
        arrays = {k: np.array(getattr(self, k), float) for k in ("t", "q", "qd", "qdd", "u")}
        n = arrays["t"].shape[0] if arrays["t"].ndim == 1 else -1
        if n < 0:
            raise TrainingError(f"teaching patterns: t must be 1-D, got shape {arrays['t'].shape}")
        problems = []
        for k in ("q", "qd", "qdd", "u"):
            if arrays[k].shape != (n, 2):
                problems.append(f"{k} must have shape ({n}, 2), got {arrays[k].shape}")
        valid = np.ones((n, 2), bool) if self.valid is None else np.array(self.valid, bool)
        if valid.shape != (n, 2):
            problems.append(f"valid must have shape ({n}, 2), got {valid.shape}")
        if problems:
            raise TrainingError("teaching patterns: " + "; ".join(problems))
        for k, a in arrays.items():
            bad = np.argwhere(~np.isfinite(a))
            if bad.size:
                raise TrainingError(f"teaching patterns ({self.source or 'unnamed'}): {k} has "
                                    f"{len(bad)} non-finite value(s), first at index {bad[0].tolist()}")
        for k, a in {**arrays, "valid": valid}.items():
            a.setflags(write=False)
            object.__setattr__(self, k, a)

    def __len__(self) -> int:
        return self.t.shape[0]

    @classmethod
    def from_plant(cls, result, *, tau_max=None, source: str = "") -> "TeachingPatterns":
        """Patterns from a :class:`pycontrol.plant.PlantResult` (actual motion, applied u).

        Parameters
        ----------
        tau_max : (2,) [N.m] the plant's torque limits; samples where a joint's torque is
            at its limit are marked invalid for that joint. None: keep every sample.
        """
        valid = None
        if tau_max is not None:
            valid = np.abs(result.tau) < np.asarray(tau_max, float) * (1 - 1e-9)
        return cls(t=result.t, q=result.q, qd=result.qd, qdd=result.qdd, u=result.u, valid=valid,
                   source=source or result.source)

    def concatenate(self, other: "TeachingPatterns") -> "TeachingPatterns":
        """These patterns followed by ``other``'s."""
        return TeachingPatterns(*(np.concatenate([getattr(self, k), getattr(other, k)])
                                  for k in ("t", "q", "qd", "qdd", "u", "valid")),
                                source=f"{self.source} + {other.source}")


@dataclass
class JointFit:
    """Record of one joint's fit.

    Attributes
    ----------
    rms_initial, rms_final : RMS command error on the patterns [rad].
    patterns : patterns used.
    parameters : fitted parameters.
    iterations : LM Jacobian evaluations or backprop epochs.
    converged : the stopping rule was met (not an iteration limit).
    history : (time [s] since the fit started, RMS [rad]) after each iteration/epoch.
    message : the solver's own words.
    """

    rms_initial: float
    rms_final: float
    patterns: int
    parameters: int
    iterations: int
    converged: bool
    history: list[tuple[float, float]] = field(default_factory=list)
    message: str = ""


@dataclass
class TrainingResult:
    """A trained network and how it got there."""

    network: GaussianNetwork
    method: str
    parameterization: str
    joints: list[JointFit]
    seconds: float

    def summary(self) -> dict:
        """JSON-ready summary (no histories)."""
        return {"method": self.method, "parameterization": self.parameterization,
                "seconds": self.seconds,
                "joints": [{k: getattr(j, k) for k in ("rms_initial", "rms_final", "patterns", "parameters",
                                                       "iterations", "converged", "message")}
                           for j in self.joints]}


# --- parameterizations -------------------------------------------------------------


def _layout(parameterization: str) -> str:
    """The parameter layout a parameterization uses ("additive" fits a subset of
    "cholesky"; "staged" fits "additive", then "cholesky")."""
    return "cholesky" if parameterization in ("additive", "staged") else parameterization


def _free_mask(parameterization: str, net: JointNetwork, scale: np.ndarray) -> np.ndarray:
    """Which entries of the layout's theta are fitted: all, except for ``"additive"``,
    where each unit keeps only its active element (the one it is narrowest in, relative to
    Z_max) free: that element's mean and precision, and the output weight."""
    n = net.n_inputs
    per = _per_unit(_layout(parameterization), n)
    if parameterization in ("cholesky", "staged", "diagonal", "paper"):
        return np.ones(net.n_units * per, bool)
    rows, cols = np.tril_indices(n)
    mask = np.zeros((net.n_units, per), bool)
    for i, active in enumerate(np.argmin(net.sigma / scale, axis=1)):
        mask[i, active] = True
        mask[i, n + np.flatnonzero((rows == active) & (cols == active))[0]] = True
        mask[i, -1] = True
    return mask.ravel()


def _per_unit(parameterization: str, n: int) -> int:
    if parameterization == "cholesky":
        return n + n * (n + 1) // 2 + 1
    if parameterization == "diagonal":
        return 2 * n + 1
    return 2 * n + n * (n + 1) // 2 + 1


@lru_cache(maxsize=None)
def _model(parameterization: str, n_units: int, n: int) -> ca.Function:
    """CasADi ``(z (n,), theta, scale (n,), h_fixed (U*n*n,)) -> (u, du/dtheta as a column)``
    for one pattern."""
    per = _per_unit(parameterization, n)
    z = ca.SX.sym("z", n)
    theta = ca.SX.sym("theta", n_units * per)
    scale = ca.SX.sym("scale", n)
    h_fixed = ca.SX.sym("h_fixed", n_units * n * n)
    rows, cols = np.tril_indices(n)
    zs = z / scale
    u = 0
    for i in range(n_units):
        t = theta[i * per:(i + 1) * per]
        if parameterization == "cholesky":
            lower = ca.SX(n, n)
            for k, (r, c) in enumerate(zip(rows, cols)):
                lower[r, c] = t[n + k]
            v = ca.mtimes(lower.T, zs - t[:n])
            d = ca.dot(v, v)
        elif parameterization == "diagonal":
            h = ca.reshape(h_fixed[i * n * n:(i + 1) * n * n], n, n)
            rs = (zs - t[:n]) * ca.exp(t[n:2 * n])
            d = ca.mtimes([rs.T, h, rs])
        else:
            h = ca.SX(n, n)
            for k, (r, c) in enumerate(zip(rows, cols)):
                h[r, c] = t[2 * n + k]
                h[c, r] = t[2 * n + k]
            rs = (z - t[:n]) / t[n:2 * n]
            d = ca.mtimes([rs.T, h, rs])
        u = u + t[per - 1] * ca.exp(-d / 2)
    return ca.Function("gnn_fit_model", [z, theta, scale, h_fixed], [u, ca.jacobian(u, theta).T],
                       ["z", "theta", "scale", "h_fixed"], ["u", "J"])


def _to_theta(net: JointNetwork, parameterization: str, scale: np.ndarray) -> np.ndarray:
    if parameterization == "paper":
        return net.theta()
    mu = net.mu / scale
    if parameterization == "diagonal":
        return np.concatenate([mu, np.log(scale / net.sigma), net.w[:, None]], axis=1).ravel()
    rows = []
    for i in range(net.n_units):
        inv = scale / net.sigma[i]
        precision = inv[:, None] * net.h[i] * inv[None, :]
        try:
            lower = _cholesky(precision)
        except np.linalg.LinAlgError:  # semi-definite: smallest jitter that factors
            lower = _cholesky(precision + 1e-14 * np.trace(precision) * np.eye(len(inv)))
        rows.append(np.concatenate([mu[i], lower[np.tril_indices(len(inv))], [net.w[i]]]))
    return np.concatenate(rows)


def _cholesky(a: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of a small SPD matrix in plain floating point.

    Not ``np.linalg.cholesky``: the result must not depend on BLAS threads or memory
    alignment (a last-bit difference in a start point changes where a sloppy fit ends)."""
    n = a.shape[0]
    lower = np.zeros_like(a)
    for i in range(n):
        for j in range(i + 1):
            s = float(a[i, j]) - sum(float(lower[i, k]) * float(lower[j, k]) for k in range(j))
            if i == j:
                if not s > 0:
                    raise np.linalg.LinAlgError("not positive definite")
                lower[i, i] = math.sqrt(s)
            else:
                lower[i, j] = s / lower[j, j]
    return lower


def _from_theta(theta: np.ndarray, parameterization: str, template: JointNetwork,
                scale: np.ndarray) -> JointNetwork:
    u, n = template.n_units, template.n_inputs
    if parameterization == "paper":
        return JointNetwork.from_theta(theta, n_units=u, n_inputs=n)
    t = theta.reshape(u, _per_unit(parameterization, n))
    mu = t[:, :n] * scale
    w = t[:, -1]
    if parameterization == "diagonal":
        return JointNetwork(mu=mu, sigma=scale * np.exp(-t[:, n:2 * n]), h=template.h, w=w)
    lower = np.zeros((u, n, n))
    rows, cols = np.tril_indices(n)
    lower[:, rows, cols] = t[:, n:-1]
    precision = (lower[:, :, None, :] * lower[:, None, :, :]).sum(axis=-1)  # L L^T without BLAS
    diag = np.diagonal(precision, axis1=1, axis2=2)
    if np.any(diag <= 0):
        raise TrainingError("fit produced a unit with zero precision in some input (sigma -> inf)")
    sigma_scaled = 1.0 / np.sqrt(diag)
    h = sigma_scaled[:, :, None] * precision * sigma_scaled[:, None, :]
    return JointNetwork(mu=mu, sigma=sigma_scaled * scale, h=0.5 * (h + np.swapaxes(h, 1, 2)), w=w)


@lru_cache(maxsize=None)
def _evaluator(parameterization: str, n_units: int, n: int, with_jacobian: bool) -> ca.Function:
    """:func:`_model`, or its value only, for CasADi's virtual machine.

    Not JIT-compiled on purpose: with CasADi 3.7.2's shell JIT the same fit gave
    different results from run to run (2 of 8 repeats differed in the 4th digit of the
    trained network's error); the virtual machine is ~6x slower here and reproducible.
    """
    model = _model(parameterization, n_units, n)
    args = model.sx_in()
    return ca.Function(f"gnn_{parameterization}_{n_units}_{n}_{int(with_jacobian)}", args,
                       model.call(args)[:2 if with_jacobian else 1])


class _Residuals:
    """Residuals ``u_net(z_k) - u_k`` and their exact Jacobian (N, P) for one joint.

    CasADi's buffer interface evaluates the mapped function straight into NumPy arrays
    (converting a large DM result costs more than computing it)."""

    def __init__(self, parameterization: str, net: JointNetwork, z: np.ndarray, u: np.ndarray,
                 scale: np.ndarray):
        count, n = z.shape
        self.u = np.asarray(u, float)
        self.n_theta = net.n_units * _per_unit(parameterization, n)
        self._z = np.asfortranarray(z.T)
        self._scale = np.ascontiguousarray(scale, dtype=float)
        self._h = np.concatenate([h.ravel(order="F") for h in net.h])
        self._theta = np.zeros(self.n_theta)
        self._out = np.zeros((1, count))
        self._jac = np.zeros((self.n_theta, count), order="F")
        self._calls = {}
        for with_jacobian in (False, True):
            mapped = _evaluator(parameterization, net.n_units, n, with_jacobian).map(
                "mapped", "serial", count, [1, 2, 3], [])
            buf, trigger = mapped.buffer()
            for i, arr in enumerate((self._z, self._theta, self._scale, self._h)):
                buf.set_arg(i, memoryview(arr))
            buf.set_res(0, memoryview(self._out))
            if with_jacobian:
                buf.set_res(1, memoryview(self._jac))
            self._calls[with_jacobian] = (mapped, buf, trigger)  # the buffer needs its function alive

    def residual(self, theta) -> np.ndarray:
        """(N,) [rad]."""
        self._theta[:] = theta
        self._calls[False][2]()
        return self._out[0] - self.u

    def residual_and_jacobian(self, theta) -> tuple[np.ndarray, np.ndarray]:
        """(N,) [rad] and (N, P) (a view, overwritten by the next call)."""
        self._theta[:] = theta
        self._calls[True][2]()
        return self._out[0] - self.u, self._jac.T


# --- the fits -----------------------------------------------------------------------


def _pattern_mask(patterns: TeachingPatterns, j: int, min_speed: float) -> np.ndarray:
    mask = patterns.valid[:, j]
    return mask & (np.abs(patterns.qd[:, j]) >= min_speed) if min_speed > 0 else mask


def _check_count(count: int, parameters: int, joint: int, min_speed: float) -> None:
    need = MIN_PATTERNS_PER_PARAMETER * parameters
    if count < need:
        extra = " (unsaturated" + (f", |qd{joint}| >= {min_speed} rad/s)" if min_speed > 0 else ")")
        raise TrainingError(f"joint {joint}: {count} teaching pattern(s){extra} for {parameters} "
                            f"parameters; need at least {need} ({MIN_PATTERNS_PER_PARAMETER} per parameter)")


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(r))))


def fit(network: GaussianNetwork, patterns: TeachingPatterns, *, method: str = "lm",
        parameterization: str | None = None, min_speed: float = 0.0, max_iterations: int | None = None,
        rate: float = 1e-3, order: str = "random", seed: int = 0, rtol: float | None = None,
        target_rms: float | None = None, ridge: float = DEFAULT_RIDGE,
        max_patterns: int | None = DEFAULT_MAX_PATTERNS) -> TrainingResult:
    """Train ``network`` on ``patterns``, each joint on its own.

    Parameters
    ----------
    network : the starting network (its inputs decide FC or NFC).
    patterns : teaching patterns from the actual plant.
    method : ``"lm"`` (batch Levenberg-Marquardt, default) or ``"backprop"`` (the paper's).
    parameterization : for LM ``"staged"`` (default: ``"additive"``, then ``"cholesky"``
        from there), ``"additive"``, ``"cholesky"``, ``"diagonal"``; ``"paper"`` (the only
        one for backprop: the paper updates its own parameters). See the module docstring.
    min_speed : drop a joint's patterns where its |qd| is below this [rad/s]: useful when
        the friction input uses the exact sgn while the plant's Coulomb friction is smooth
        (5 v_fric took case 2 from 7.8e-3 to 9.2e-4 mm); not needed, and a loss of the
        low-speed friction to learn, when the input is regularized like the plant.
    max_iterations : LM residual evaluations per stage (default 100) or backprop epochs (default 50).
    rate : backprop learning rate (the paper: 0.001).
    order : backprop pattern order per epoch, ``"random"`` (reshuffled, from ``seed``) or ``"time"``.
    seed : random seed of the backprop order.
    rtol : stop when the RMS improves by less than this fraction (LM: ``ftol``; default
        1e-10 for LM, 1e-4 per epoch for backprop).
    target_rms : also stop as soon as the RMS [rad] is at or below this (for benchmarks).
    ridge : weight [rad^2] of the prior ``ridge * sum(((theta - theta_start) / scale)^2)``
        added to the mean squared command error (scale: 1 for the scaled means and
        precision factors, |w| for the weights); 0 switches it off.
    max_patterns : use at most this many patterns per joint (evenly thinned); None: all.

    Raises
    ------
    TrainingError
        Too few patterns, non-finite inputs, a diverging or invalid result.
    """
    if method not in METHODS:
        raise TrainingError(f"method must be one of {METHODS}, not {method!r}")
    if parameterization is None:
        parameterization = "staged" if method == "lm" else "paper"
    if parameterization not in PARAMETERIZATIONS:
        raise TrainingError(f"parameterization must be one of {PARAMETERIZATIONS}, not {parameterization!r}")
    if method == "backprop" and parameterization != "paper":
        raise TrainingError("backpropagation updates the paper's own parameters: "
                            "use parameterization='paper'")
    if order not in ("random", "time"):
        raise TrainingError(f"order must be 'random' or 'time', not {order!r}")
    if not (math.isfinite(rate) and rate > 0):
        raise TrainingError(f"rate = {rate!r}: must be a finite number > 0")
    try:
        z_all = network.features(patterns.q, patterns.qd, patterns.qdd)
    except GnnError as exc:
        raise TrainingError(f"teaching patterns: {exc}") from None
    start = time.perf_counter()
    joints, fits = [], []
    for j, net in enumerate(network.joints):
        index = np.flatnonzero(_pattern_mask(patterns, j, min_speed))
        n_param = int(_free_mask(parameterization, net, network.z_max[j]).sum())
        _check_count(index.size, n_param, j + 1, min_speed)
        if max_patterns is not None and index.size > max_patterns:
            index = index[np.round(np.linspace(0, index.size - 1, max_patterns)).astype(int)]
        z, u = z_all[index, j, :], patterns.u[index, j]
        if method == "lm":
            lm = dict(max_iterations=max_iterations or 100, rtol=rtol if rtol is not None else 1e-10,
                      target_rms=target_rms, ridge=ridge)
            if parameterization == "staged":
                _, record, theta = _fit_lm(net, z, u, network.z_max[j], "additive", **lm)
                new, second, _ = _fit_lm(net, z, u, network.z_max[j], "cholesky", theta_start=theta, **lm)
                record = _chain(record, second)
            else:
                new, record, _ = _fit_lm(net, z, u, network.z_max[j], parameterization, **lm)
        else:
            new, record = _fit_backprop(net, z, u, rate=rate, order=order, seed=seed + j,
                                        max_epochs=max_iterations or 50,
                                        rtol=rtol if rtol is not None else 1e-4, target_rms=target_rms)
        joints.append(new)
        fits.append(record)
    seconds = time.perf_counter() - start
    trained = network.with_joints(joints, training={
        "method": method, "parameterization": parameterization, "patterns": len(patterns),
        "min_speed": min_speed, "seed": seed,
        "rms_rad": [f.rms_final for f in fits]})
    return TrainingResult(network=trained, method=method, parameterization=parameterization,
                          joints=fits, seconds=seconds)


def _prior_scale(theta0: np.ndarray, parameterization: str, n_units: int) -> np.ndarray:
    """Scale of each parameter for the ridge term: 1 for scaled means and precision
    factors, |w0| for the output weights (so the ridge is unit-free)."""
    scale = np.ones_like(theta0)
    per = len(theta0) // n_units
    w = theta0[per - 1::per]
    scale[per - 1::per] = np.where(np.abs(w) > 0, np.abs(w), 1.0)
    return scale


class _Reached(Exception):
    """Raised inside the residual callback to stop a fit at a target RMS."""


def _chain(first: JointFit, second: JointFit) -> JointFit:
    """One record of two consecutive fits."""
    offset = first.history[-1][0] if first.history else 0.0
    return JointFit(rms_initial=first.rms_initial, rms_final=second.rms_final, patterns=second.patterns,
                    parameters=second.parameters, iterations=first.iterations + second.iterations,
                    converged=second.converged,
                    history=first.history + [(t + offset, r) for t, r in second.history],
                    message=f"additive: {first.message}; all: {second.message}")


def _fit_lm(net: JointNetwork, z, u, scale, parameterization, *, max_iterations, rtol, target_rms, ridge,
            theta_start=None):
    """Fit one joint; returns (network, record, theta). ``theta_start`` (in the layout's
    coordinates) replaces ``net``'s own parameters as start and prior centre."""
    layout = _layout(parameterization)
    res = _Residuals(layout, net, z, u, scale)
    theta0 = _to_theta(net, layout, scale) if theta_start is None else np.array(theta_start, float)
    free = _free_mask(parameterization, net, scale)
    prior = _prior_scale(theta0, layout, net.n_units)[free]
    count = len(u)
    r0 = _rms(res.residual(theta0))
    root_ridge = math.sqrt(ridge)
    history: list[tuple[float, float]] = []
    best = {"x": theta0[free], "cost": math.inf}
    start = time.perf_counter()

    def full(x):
        theta = theta0.copy()
        theta[free] = x
        return theta

    def residual(x):
        r = res.residual(full(x))
        rms = _rms(r)
        if not math.isfinite(rms):
            return np.full(count + len(x), 1e30)  # LM rejects the step
        prior_rows = root_ridge * (x - theta0[free]) / prior
        cost = rms * rms + float(prior_rows @ prior_rows)
        if cost < best["cost"]:
            best.update(x=np.array(x), cost=cost)
            history.append((time.perf_counter() - start, rms))
            if target_rms is not None and rms <= target_rms:
                raise _Reached
        return np.concatenate([r / math.sqrt(count), prior_rows])

    def jacobian(x):
        _, jac = res.residual_and_jacobian(full(x))
        return np.vstack([jac[:, free] / math.sqrt(count), np.diag(root_ridge / prior)])

    try:
        sol = least_squares(residual, theta0[free], jac=jacobian, method="trf", tr_solver="exact",
                            x_scale="jac", ftol=rtol, xtol=rtol, gtol=1e-15, max_nfev=max_iterations)
        converged, message, iterations = sol.status > 0, str(sol.message), int(sol.njev or sol.nfev)
    except _Reached:
        converged, message, iterations = True, f"reached target RMS {target_rms:g} rad", len(history)
    theta = full(best["x"])
    rms = _rms(res.residual(theta))
    if not math.isfinite(rms) or (ridge == 0 and rms > r0 * (1 + 1e-12)):
        raise TrainingError(f"Levenberg-Marquardt fit failed: RMS {rms:g} rad from {r0:g} rad ({message})")
    try:
        new = _from_theta(theta, layout, net, scale)
    except GnnError as exc:
        raise TrainingError(f"Levenberg-Marquardt ({parameterization}) produced an invalid network: "
                            f"{exc}") from None
    record = JointFit(rms_initial=r0, rms_final=rms, patterns=count, parameters=int(free.sum()),
                      iterations=iterations, converged=converged, history=history, message=message)
    return new, record, theta


@lru_cache(maxsize=None)
def _sgd_epoch(n_units: int, n: int, count: int, rate: float) -> ca.Function:
    """One epoch of per-pattern descent: fold ``theta <- theta - rate e dU/dtheta`` over patterns."""
    model = _model("paper", n_units, n)
    theta = ca.MX.sym("theta", model.size1_in(1))
    pattern = ca.MX.sym("pattern", n + 1)  # [z (n), u]
    out, jac = model(pattern[:n], theta, ca.DM.ones(n), ca.DM.zeros(n_units * n * n))
    step = ca.Function("sgd_step", [theta, pattern], [theta - rate * (out - pattern[n]) * jac])
    return step.fold(count)


def _fit_backprop(net: JointNetwork, z, u, *, rate, order, seed, max_epochs, rtol, target_rms):
    rng = np.random.default_rng(seed)
    res = _Residuals("paper", net, z, u, np.ones(net.n_inputs))
    theta = net.theta()
    r0 = _rms(res.residual(theta))
    epoch_fn = _sgd_epoch(net.n_units, net.n_inputs, len(u), float(rate))
    data = np.vstack([z.T, u[None, :]])
    history, start = [], time.perf_counter()
    previous, converged, message, epoch = r0, False, "epoch limit reached", 0
    for epoch in range(1, max_epochs + 1):
        idx = rng.permutation(len(u)) if order == "random" else np.arange(len(u))
        theta = np.asarray(epoch_fn(theta, data[:, idx])).ravel()
        rms = _rms(res.residual(theta))
        history.append((time.perf_counter() - start, rms))
        if not math.isfinite(rms) or rms > DIVERGENCE_FACTOR * r0:
            raise TrainingError(f"backpropagation diverged at epoch {epoch}: RMS {rms:g} rad from "
                                f"{r0:g} rad (learning rate {rate:g} too large?)")
        if target_rms is not None and rms <= target_rms:
            converged, message = True, f"reached target RMS {target_rms:g} rad"
            break
        if abs(previous - rms) <= rtol * previous:
            converged, message = True, f"RMS changed by less than {rtol:g} over one epoch"
            break
        previous = rms
    try:
        new = JointNetwork.from_theta(theta, n_units=net.n_units, n_inputs=net.n_inputs)
    except GnnError as exc:
        raise TrainingError(f"backpropagation produced an invalid network: {exc}") from None
    return new, JointFit(rms_initial=r0, rms_final=history[-1][1], patterns=len(u), parameters=len(theta),
                         iterations=epoch, converged=converged, history=history, message=message)


def rms_error(network: GaussianNetwork, patterns: TeachingPatterns) -> np.ndarray:
    """RMS of ``network(Z(actual motion)) - u_applied`` per joint, (2,) [rad]."""
    u = network.command(patterns.q, patterns.qd, patterns.qdd)
    return np.sqrt(np.mean((u - patterns.u) ** 2, axis=0))
