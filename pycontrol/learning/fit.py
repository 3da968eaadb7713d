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
  fits the trust region, solved through an SVD of the scaled Jacobian) on the normal
  equations in factored form (:func:`_fit_lm`). Not MINPACK (``method="lm"`` of scipy):
  it converged about twice as fast here but scipy 1.17's MINPACK returned different
  steps for identical residuals and Jacobians depending on the process's earlier history
  (seen in a trace of the calls), so trained networks were not reproducible; this fit is,
  bit for bit, in any process (tested);
* ``method="backprop"``: the paper's per-pattern gradient descent on ``e^2 / 2``
  (learning rate 0.001) in the paper's own parameters, epoch after epoch until the RMS
  error changes by less than ``rtol`` per epoch; the per-pattern loop runs inside CasADi
  (``Function.fold``). ``bench/training.py`` compares the two.

How the batch fit gets its numbers (issue 9; times for one evaluation at 500 patterns of
the FC network's 210 parameters, one BLAS thread, the 2-core machine lightly loaded):

* The residuals and their exact Jacobian are compiled: CasADi generates C for a block of
  :data:`KERNEL_BLOCK` patterns (a serial map of the per-pattern expression, the last
  block padded with zero-weight patterns), the system C compiler builds it
  (:data:`pycontrol.kernels.CFLAGS`: no fast-math, no fused multiply-add contraction) and the
  library is cached under a hash of its source in ``$PYCONTROL_CACHE/kernels``
  (:func:`pycontrol.kernels.compiled`; ~2 s once per network shape and machine). Not CasADi's
  shell JIT: with CasADi 3.7.2 it gave run-to-run different fits (see
  :func:`_evaluator`).
* The reduction over the patterns is LAPACK's: each block's ``[J | r]`` is folded into
  the running triangle of a Householder QR (:class:`_Linearization`), giving R and
  ``Q^T r`` with ``R^T R = J^T J`` and ``R^T Q^T r = J^T r``; the solver then works on
  P + 1 rows instead of N + P (its SVD: 5.7 ms instead of 12.8 ms). Measured
  alternatives: CasADi's own generated dense products (a map with ``mtimes``, the
  reduction inside the generated code) 15.3 ms per evaluation, as a triple loop over
  sparsity indices; the virtual machine's Jacobian with NumPy's J^T J 1.9 ms; the
  compiled Jacobian with BLAS ``dsyrk`` 0.8 ms; with the QR 3.7 ms (``dgeqrf`` of the
  stacked rows with scipy's default workspace; LAPACK's own workspace made it 1.8x faster,
  and ``dtpqrt``, which leaves the triangle's zeros alone, 1.45x faster again). The QR costs more
  than ``dsyrk`` on purpose: forming J^T J squares the condition number, and its
  rounding (~1e-16 of its largest eigenvalue) lies above the ridge's curvature (2.5e-17
  of it for the scaled means and precisions at the appendix start, less for the large
  weights), in the directions the patterns do not see, the very ones the ridge is for.
  On J^T J, :func:`scipy.optimize.minimize` ``method="trust-exact"`` (Moré-Sorensen's
  exact trust-region step) took its hard-case step along the noisy smallest
  eigenvector: steps rejected, the region shrank to 1e-5, 100 iterations ended at RMS
  3e-6 rad on ideal patterns where the SVD fit reaches 1e-9; with a least damping of
  1e-13 it fitted those, but the all-at-once fit on the mismatched plant stalled (RMS
  4.9e-4 rad against 5.9e-6); least_squares' trust-region algorithm, written out on an
  eigendecomposition of J^T J, fitted the patterns but generalized worse (Table 1 case 3 E_fc 3.0e-4 mm
  against 7.3e-5, case 1 all-at-once 3.3e-4 against 2.6e-5). From the QR factor the
  steps are the former fit's: with its settings (2000 patterns, 100 evaluations a stage)
  the three cases' E_fc and the all-at-once fits reproduce to three digits, the other
  networks within 7 % (where the former fit stopped depended on BLAS rounding).
* BLAS runs on one thread during a fit (``threadpoolctl``): results then do not depend
  on the machine's thread setting, and on a busy 2-core machine two BLAS threads spinning
  against other work had made each fit about ten times slower.
* Patterns and stopping, chosen from E_rms on the plant (``pycontrol table1``, GNN-FC
  on the circle [mm]; nominal inverse on the mismatched plant 0.346 mm)::

      setting                     case 1   case 2   case 3    mismatch  mismatch, all at once
      250 patterns, rtol 1e-3     1.4e-4   1.4e-5   7.3e-5    0.0088    0.0036
      500                         1.1e-5   1.5e-5   7.3e-5    0.027     0.018
      1000                        1.1e-5   1.4e-5   7.3e-5    0.052     0.0042
      2000 (default)              1.1e-5   1.3e-5   7.3e-5    0.014     0.0041
      2000, rtol 1e-2             1.2e-5   1.2e-5   7.3e-5    0.043
      2000, rtol 3e-4             1.1e-5   1.3e-5   7.3e-5    0.013
      2000, rtol 1e-4             1.1e-5   1.4e-5   7.3e-5    0.018
      2000, former stop (ftol     1.1e-5   1.4e-5   7.3e-5    0.037     0.0041
      1e-10: 100 evaluations)

  Table 1's cases need 500 patterns (250 lose case 1); below 1000 the mismatched plant's
  fits scatter (all at once: 0.0036 mm at 250, 0.018 at 500). Table 1's E_fc stays
  within 10 % of the former fit's for thresholds from 1e-4 to 1e-3 while the fit stops
  sooner (the rule: two consecutive accepted steps each improving the RMS command error
  by less than ``rtol``, see :func:`fit`); at 1e-2 case 1 loses 7 %. The staged fit on
  the mismatched plant is not converged within 100 evaluations a stage, and where it
  stops decides its error on the circle, which does not follow its training RMS (at 1000
  patterns 0.011-0.052 mm for thresholds from 3e-4 to 1e-2; 0.0095-0.019 mm after 500 to
  1000 evaluations a stage): at 2000 patterns it stayed 19-27x better than the nominal
  inverse for 1e-4, 3e-4 and 1e-3, at 1000 patterns 6.6-8.4x for 3e-4 and 1e-3. Hence
  :data:`DEFAULT_MAX_PATTERNS` = 2000 and :data:`DEFAULT_LM_RTOL` = 1e-3.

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
best on Table 1's circles (case 1 / 2 / 3: 1.1e-5 / 1.3e-5 / 7.3e-5 mm, against 2.8e-5 /
1.5e-4 / 1.1e-4 mm fitting all 21 at once, ``gnn_fc_cholesky``); on the plant the nominal
model gets wrong (mismatch case, nominal inverse 0.346 mm) the additive network cannot
hold the Stribeck friction near zero speed (0.035 mm, measured with the former fit), the
staged fit gets 0.014 mm (0.033-0.037 mm with the former fit, 0.008-0.052 mm with other
hold rules, solvers, pattern counts and thresholds: sensitive there, see above) and the
all-at-once fit 0.0041 mm. The staged fit stays the default for the paper's cases; for a
plant far from its nominal model the all-at-once fit is the better choice.
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass, field, replace
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.linalg import lapack
from scipy.optimize import least_squares
from threadpoolctl import threadpool_limits

from pycontrol.errors import ContourError
from pycontrol.kernels import compiled
from pycontrol.learning.network import GaussianNetwork, GnnError, JointNetwork

PARAMETERIZATIONS = ("staged", "additive", "cholesky", "diagonal", "paper")
METHODS = ("lm", "backprop")
#: Default ridge weight [rad^2]: a unit change of a scaled parameter costs as much as an
#: RMS command error of sqrt(ridge) = 1e-7 rad (see :func:`fit`).
DEFAULT_RIDGE = 1e-14
#: Patterns per joint a fit uses at most (evenly thinned in time): the patterns of a
#: smooth trajectory sampled at 1 ms are highly redundant.
DEFAULT_MAX_PATTERNS = 2000
#: Levenberg-Marquardt: residual evaluations per stage at most, and the relative
#: improvement per step below which it stops (see :func:`fit`).
DEFAULT_LM_EVALUATIONS = 100
DEFAULT_LM_RTOL = 1e-3
#: ... and the RMS command error [rad] at which it stops at once: tied to the metric, a
#: command error of 1e-8 rad moves the tool by about 3e-6 mm (links of 0.25 + 0.215 m), a
#: third of the best E_rms the networks reach on Table 1's circles. Measured (``pycontrol
#: table1 --cases case1,case2,case3,mismatch --no-variants``): E_fc 1.04e-5 / 1.02e-5 /
#: 5.10e-5 mm for cases 1 / 2 / 3 against 1.10e-5 / 1.31e-5 / 7.29e-5 mm fitting on to the
#: relative rule alone (the fit stops before it starts fitting the patterns' last details),
#: 44 s against 51 s; 3e-8 rad gave case 1 1.7e-5 mm. The mismatched plant never gets there
#: (its residual is not in the networks' span) and stops by the relative rule, as before.
DEFAULT_LM_TARGET_RMS = 1e-8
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


# --- compiled normal equations ------------------------------------------------------

#: Patterns per call of a compiled kernel; the last block is padded with zero-weight
#: patterns, so one library serves every pattern count.
KERNEL_BLOCK = 512
#: Column panel of the blocked QR (LAPACK ``dtpqrt``'s NB: 16, 32 and 64 within 5 %, measured).
QR_PANEL = 32
@lru_cache(maxsize=None)
def _fit_kernels(parameterization: str, n_units: int, n: int, free: tuple[int, ...]
                 ) -> tuple[ca.Function, ca.Function]:
    """Compiled kernels over one block of :data:`KERNEL_BLOCK` patterns.

    ``(z (n, B), u (1, B), weight (1, B), theta, scale (n,), h_fixed) -> r (1, B)`` with
    ``r_k = weight_k (u_net(z_k) - u_k)``, and the same with a second output, the
    weighted Jacobian ``weight_k du_net(z_k)/dtheta[free]`` (F, B), F = len(free).
    """
    model = _model(parameterization, n_units, n)
    z, theta, scale, h_fixed = model.sx_in()
    u, weight = ca.SX.sym("u"), ca.SX.sym("weight")
    out = model.call([z, theta, scale, h_fixed])[0]
    residual = weight * (out - u)
    jacobian = weight * ca.jacobian(out, theta[list(free)]).T
    tag = hashlib.sha256(np.asarray(free, np.int64).tobytes()).hexdigest()[:8]
    stem = f"gnn_{parameterization}_{n_units}x{n}_{tag}_b{KERNEL_BLOCK}"
    functions = []
    for suffix, outputs in (("r", [residual]), ("rj", [residual, jacobian])):
        one = ca.Function(f"{stem}_{suffix}_one", [z, u, weight, theta, scale, h_fixed], outputs)
        functions.append(one.map(f"{stem}_{suffix}", "serial", KERNEL_BLOCK, [3, 4, 5], []))
    loaded = compiled(functions, stem=stem)
    return loaded[f"{stem}_r"], loaded[f"{stem}_rj"]


class _Linearization:
    """One joint's residuals and their exact Jacobian J with respect to the free
    parameters, reduced over the patterns to a triangular factor.

    The compiled kernels (:func:`_fit_kernels`) evaluate residuals and Jacobian block by
    block into a small buffer (F x :data:`KERNEL_BLOCK`, CasADi's buffer interface);
    LAPACK's Householder QR of a triangle over a full block (``dtpqrt``) folds each block
    into the running (F + 1) x (F + 1) triangle of ``[J | r]``, in a fixed order. The result is R with
    ``R^T R = J^T J`` and ``Q^T r`` with ``R^T Q^T r = J^T r``, the normal equations'
    matrices in factored form: forming J^T J itself squares the condition number and
    loses the ridge below its rounding (see the module docstring)."""

    def __init__(self, parameterization: str, net: JointNetwork, z: np.ndarray, u: np.ndarray,
                 scale: np.ndarray, free: np.ndarray):
        count, n = z.shape
        block = KERNEL_BLOCK
        blocks = -(-count // block)
        self.count = count
        self.free = np.flatnonzero(free)
        value, jacobian = _fit_kernels(parameterization, net.n_units, n, tuple(self.free.tolist()))
        pad = np.full(blocks * block, count - 1)  # padding repeats the last pattern with weight 0
        pad[:count] = np.arange(count)
        self._z = np.ascontiguousarray(np.asarray(z, float)[pad].reshape(blocks, block, n))
        self._u = np.ascontiguousarray(np.asarray(u, float)[pad].reshape(blocks, block))
        self._weight = (np.arange(blocks * block) < count).astype(float).reshape(blocks, block)
        self._theta = np.zeros(net.n_units * _per_unit(parameterization, n))
        self._scale = np.ascontiguousarray(scale, dtype=float)
        self._h = np.concatenate([h.ravel(order="F") for h in net.h])
        self._r = np.zeros(block)
        self._jac = np.zeros((self.free.size, block), order="F")
        self._calls = []
        for function, results in ((value, (self._r,)), (jacobian, (self._r, self._jac))):
            buf, trigger = function.buffer()
            for i, arr in ((3, self._theta), (4, self._scale), (5, self._h)):
                buf.set_arg(i, memoryview(arr))
            for i, arr in enumerate(results):
                buf.set_res(i, memoryview(arr))
            self._calls.append((function, buf, trigger))  # the buffer needs its function alive

    def _blocks(self, which: int, theta):
        function, buf, trigger = self._calls[which]
        self._theta[:] = theta
        for b in range(self._z.shape[0]):
            for i, arr in enumerate((self._z[b], self._u[b], self._weight[b])):
                buf.set_arg(i, memoryview(arr))
            trigger()
            yield

    def value(self, theta) -> float:
        """Residual sum of squares [rad^2] at ``theta`` (the layout's full vector)."""
        rss = 0.0
        for _ in self._blocks(0, theta):
            rss += float(self._r @ self._r)
        return rss

    def factor(self, theta, top: np.ndarray) -> np.ndarray:
        """Upper triangle (F + 1, F + 1) of the QR factorization of
        ``[[top], [J / sqrt(N), r / sqrt(N)]]``.

        Parameters
        ----------
        theta : the layout's full parameter vector.
        top : (F + 1, F + 1) upper triangular rows placed above the patterns' (the ridge).

        Returns
        -------
        ``[[R, Q^T f], [0, rho]]`` (``R^T R`` is the Gauss-Newton matrix, ``R^T Q^T f`` the
        gradient, ``|Q^T f|^2 + rho^2`` the sum of squares of the stacked residuals f) and
        the patterns' residual sum of squares [rad^2].
        """
        size = self.free.size + 1
        triangle = np.asfortranarray(np.triu(top))
        rows = np.zeros((KERNEL_BLOCK, size), order="F")  # one block's [J | r] / sqrt(N)
        root, rss = 1.0 / math.sqrt(self.count), 0.0
        for _ in self._blocks(1, theta):
            rss += float(self._r @ self._r)
            np.multiply(self._jac.T, root, out=rows[:, :-1])
            np.multiply(self._r, root, out=rows[:, -1])
            # LAPACK's QR of a triangle over a full block: the triangle's zeros untouched
            # (1.45x faster than dgeqrf of the stacked rows, measured 211 + 512 rows x 211)
            triangle, rows, _, info = lapack.dtpqrt(0, min(QR_PANEL, size), triangle, rows, overwrite_a=1, overwrite_b=1)
            if info != 0:
                raise TrainingError(f"LAPACK dtpqrt failed (info {info}) folding the patterns' Jacobian")
        return np.triu(triangle), rss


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
        target_rms: float | None = DEFAULT_LM_TARGET_RMS, ridge: float = DEFAULT_RIDGE,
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
    max_iterations : LM residual evaluations per stage (default :data:`DEFAULT_LM_EVALUATIONS`)
        or backprop epochs (default 50).
    rate : backprop learning rate (the paper: 0.001).
    order : backprop pattern order per epoch, ``"random"`` (reshuffled, from ``seed``) or ``"time"``.
    seed : random seed of the backprop order.
    rtol : LM (default :data:`DEFAULT_LM_RTOL`): stop when two consecutive accepted steps
        each improve the RMS command error (with the ridge) by less than this fraction, the
        second by no more than the first, once the RMS is at most half its start (a start
        where only the weights are visible, the residual network's, improves slowly at
        first); backprop (default 1e-4): when the RMS changes by less than this per epoch.
    target_rms : also stop as soon as the RMS [rad] is at or below this (default
        :data:`DEFAULT_LM_TARGET_RMS`; None: only the relative rule).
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
    # one BLAS thread: the same bits whatever the machine's thread setting, and no
    # threads spinning against other work on small (P x P) products
    with threadpool_limits(limits=1, user_api="blas"):
        for j, net in enumerate(network.joints):
            index = np.flatnonzero(_pattern_mask(patterns, j, min_speed))
            n_param = int(_free_mask(parameterization, net, network.z_max[j]).sum())
            _check_count(index.size, n_param, j + 1, min_speed)
            if max_patterns is not None and index.size > max_patterns:
                index = index[np.round(np.linspace(0, index.size - 1, max_patterns)).astype(int)]
            z, u = z_all[index, j, :], patterns.u[index, j]
            if method == "lm":
                lm = dict(max_iterations=max_iterations or DEFAULT_LM_EVALUATIONS,
                          rtol=DEFAULT_LM_RTOL if rtol is None else rtol,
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
    coordinates) replaces ``net``'s own parameters as start and prior centre.

    Levenberg-Marquardt in trust-region form, :func:`scipy.optimize.least_squares`
    ``method="trf"`` (without bounds each step is the damped Gauss-Newton step whose
    Levenberg-Marquardt parameter fits the trust region, from an SVD of the scaled
    Jacobian; ``x_scale="jac"``), on the residuals ``f = [r / sqrt(N), sqrt(ridge) (x -
    x0) / s]`` in factored form: at every point the solver gets the P + 1 rows
    ``[Q^T f, rho]`` and ``[R, 0]`` of :meth:`_Linearization.factor` instead of the N + P
    rows of f and its Jacobian. They have the same sum of squares, gradient ``J^T f``,
    Gauss-Newton matrix ``J^T J`` and singular values, so the steps are the same.

    The solver's own ``ftol`` is off: it fires on the tiny first steps a fit takes after its
    trust region has collapsed at a poor start (measured: the all-at-once fit on the
    mismatched plant stopped at its start). Instead the callback stops at ``target_rms``,
    or when two consecutive accepted steps each improve ``sqrt(2 F)`` (the RMS command
    error with the ridge) by less than ``rtol``, the second by no more than the first (not
    while the gains grow again), once the RMS is at most half its start (the residual
    network starts with zero weights, where only the weights are visible and the first
    steps gain ~6e-4 each).
    """
    layout = _layout(parameterization)
    theta0 = _to_theta(net, layout, scale) if theta_start is None else np.array(theta_start, float)
    free = _free_mask(parameterization, net, scale)
    residuals = _Linearization(layout, net, z, u, scale, free)
    count, size = len(u), int(free.sum())
    x0 = theta0[free]
    root_prior = math.sqrt(ridge) / _prior_scale(theta0, layout, net.n_units)[free]
    ridge_rows = np.zeros((size + 1, size + 1))
    ridge_rows[np.arange(size), np.arange(size)] = root_prior
    cache: dict = {"x": None}
    evaluated: dict[bytes, float] = {}  # RMS [rad] at every point the solver tried
    history: list[tuple[float, float]] = []
    start = time.perf_counter()

    def theta_of(x):
        theta = theta0.copy()
        theta[free] = x
        return theta

    def linearized(x):
        if cache["x"] is None or not np.array_equal(cache["x"], x):
            ridge_rows[:size, -1] = root_prior * (x - x0)
            triangle, rss = residuals.factor(theta_of(x), ridge_rows)
            jacobian = np.zeros((size + 1, size))
            jacobian[:size] = triangle[:size, :size]
            cache.update(x=np.array(x), f=triangle[:, -1].copy(), jacobian=jacobian)
            evaluated[cache["x"].tobytes()] = math.sqrt(rss / count)
        return cache

    def record(x):
        key = np.asarray(x, float).tobytes()
        if key not in evaluated:
            linearized(x)
        rms = evaluated[key]
        if not history or rms < history[-1][1]:
            history.append((time.perf_counter() - start, rms))
        return rms

    progress = {"cost": None, "gains": [], "reason": None}

    def callback(intermediate_result):
        rms, cost = record(intermediate_result.x), float(intermediate_result.cost)
        if target_rms is not None and rms <= target_rms:
            progress["reason"] = f"reached target RMS {target_rms:g} rad"
            raise StopIteration
        if progress["cost"] is not None and cost < progress["cost"]:  # an accepted step
            gains = progress["gains"]
            gains.append(1.0 - math.sqrt(cost / progress["cost"]))
            if len(gains) >= 2 and gains[-2] < rtol and gains[-1] <= gains[-2] and rms <= r0 / 2:
                progress["reason"] = (f"two steps improved the RMS with the ridge by {gains[-2]:.2g} and "
                                      f"{gains[-1]:.2g} < rtol {rtol:g}")
                raise StopIteration
        progress["cost"] = cost

    evaluated[x0.tobytes()] = math.sqrt(residuals.value(theta0) / count)
    r0 = record(x0)
    if not math.isfinite(r0):
        raise TrainingError(f"Levenberg-Marquardt ({parameterization}): RMS command error at the start is {r0!r}")
    if target_rms is not None and r0 <= target_rms:
        return net if theta_start is None else _from_theta(theta0, layout, net, scale), JointFit(
            rms_initial=r0, rms_final=r0, patterns=count, parameters=size, iterations=0, converged=True,
            history=history, message=f"start at target RMS {target_rms:g} rad"), theta0
    progress["cost"] = 0.5 * float(linearized(x0)["f"] @ linearized(x0)["f"])
    sol = least_squares(lambda x: linearized(x)["f"], x0, jac=lambda x: linearized(x)["jacobian"],
                        method="trf", tr_solver="exact", x_scale="jac", ftol=None, xtol=1e-15, gtol=1e-15,
                        max_nfev=max_iterations, callback=callback)
    if sol.status == -2:
        converged, message = True, progress["reason"]
    else:
        converged, message = sol.status > 0, str(sol.message)
    rms = record(sol.x)
    if not math.isfinite(rms) or (ridge == 0 and rms > r0 * (1 + 1e-12)):
        raise TrainingError(f"Levenberg-Marquardt fit failed: RMS {rms:g} rad from {r0:g} rad ({message})")
    theta = theta_of(sol.x)
    try:
        new = _from_theta(theta, layout, net, scale)
    except GnnError as exc:
        raise TrainingError(f"Levenberg-Marquardt ({parameterization}) produced an invalid network: "
                            f"{exc}") from None
    fit_record = JointFit(rms_initial=r0, rms_final=rms, patterns=count, parameters=size,
                          iterations=int(sol.nfev), converged=converged, history=history, message=message)
    return new, fit_record, theta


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
