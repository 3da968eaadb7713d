"""Batch Levenberg-Marquardt fit of one joint's network (``method="lm"`` of
:func:`pycontrol.learning.training.fit`, the default).

Levenberg-Marquardt in trust-region form (:func:`scipy.optimize.least_squares`
``method="trf", tr_solver="exact"``: without bounds each step is the damped Gauss-Newton
step whose Levenberg-Marquardt parameter fits the trust region, solved through an SVD of
the scaled Jacobian) on the normal equations in factored form (:func:`_fit_lm`), in a
parameter layout of :mod:`pycontrol.learning.joint`. Not MINPACK (``method="lm"`` of
scipy): scipy 1.17's MINPACK returned different steps for identical residuals and
Jacobians depending on the process's earlier history, so trained networks were not
reproducible; this fit is, bit for bit, in any process (tested).

How the fit gets its numbers:

* The residuals and their exact Jacobian are compiled: CasADi generates C for a block of
  :data:`KERNEL_BLOCK` patterns (a serial map of the per-pattern expression, the last
  block padded with zero-weight patterns), the system C compiler builds it
  (:data:`pycontrol.kernels.CFLAGS`: no fast-math, no fused multiply-add contraction) and
  the library is cached under a hash of its source in ``$PYCONTROL_CACHE/kernels``
  (:func:`pycontrol.kernels.compiled`; built once per network shape and machine). Not
  CasADi's shell JIT: it gave run-to-run different fits (see
  :func:`pycontrol.learning.joint._evaluator`).
* The reduction over the patterns is LAPACK's: each block's ``[J | r]`` is folded into
  the running triangle of a Householder QR (:class:`_Linearization`, ``dtpqrt``: the QR
  of a triangle over a full block, the triangle's zeros untouched), giving R and
  ``Q^T r`` with ``R^T R = J^T J`` and ``R^T Q^T r = J^T r``; the solver then works on
  P + 1 rows instead of N + P. A QR rather than the cheaper J^T J (BLAS ``dsyrk``) on
  purpose: forming J^T J squares the condition number, and its rounding (~1e-16 of its
  largest eigenvalue) lies above the ridge's curvature in the directions the patterns do
  not see, the very ones the ridge is for. On J^T J, Moré-Sorensen's exact trust-region
  step (:func:`scipy.optimize.minimize` ``method="trust-exact"``) took its hard-case step
  along the noisy smallest eigenvector and stalled, and least_squares' trust-region
  algorithm written out on an eigendecomposition of J^T J fitted the patterns but
  generalized worse.

Stopping: the relative rule of :data:`DEFAULT_LM_RTOL` (see :func:`_fit_lm`) was chosen
from E_rms on the plant (``pycontrol table1``): Table 1's errors hardly depend on the
threshold between 1e-4 and 1e-3 while the fit stops sooner at the larger one; at 1e-2
they begin to suffer. The staged fit on the mismatched plant does not converge within
:data:`DEFAULT_LM_EVALUATIONS` evaluations a stage, and where it stops decides its error
on the circle, which does not follow its training RMS.
"""

from __future__ import annotations

import hashlib
import math
import time
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.linalg import lapack

from pycontrol.kernels import compiled
from pycontrol.learning.joint import (JointFit, _free_mask, _from_theta, _layout, _model, _per_unit,
                                      _to_theta)
from pycontrol.learning.network import GnnError, JointNetwork
from pycontrol.learning.patterns import TrainingError

#: Default ridge weight [rad^2]: a unit change of a scaled parameter costs as much as an
#: RMS command error of sqrt(ridge) = 1e-7 rad (see :func:`pycontrol.learning.training.fit`).
DEFAULT_RIDGE = 1e-14
#: Levenberg-Marquardt: residual evaluations per stage at most, and the relative
#: improvement per step below which it stops (see :func:`pycontrol.learning.training.fit`).
DEFAULT_LM_EVALUATIONS = 100
DEFAULT_LM_RTOL = 1e-3
#: ... and the RMS command error [rad] at which it stops at once: tied to the metric, a
#: command error of 1e-8 rad moves the tool by about 3e-6 mm (links of 0.25 + 0.215 m),
#: below the E_rms the networks reach on Table 1's circles; stopping there also keeps the
#: fit from going on to fit the patterns' last details, which generalizes worse. The
#: mismatched plant never gets there (its residual is not in the networks' span) and
#: stops by the relative rule.
DEFAULT_LM_TARGET_RMS = 1e-8

#: Patterns per call of a compiled kernel; the last block is padded with zero-weight
#: patterns, so one library serves every pattern count.
KERNEL_BLOCK = 512
#: Column panel of the blocked QR (LAPACK ``dtpqrt``'s NB; not critical).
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
            triangle, rows, _, info = lapack.dtpqrt(0, min(QR_PANEL, size), triangle, rows, overwrite_a=1, overwrite_b=1)
            if info != 0:
                raise TrainingError(f"LAPACK dtpqrt failed (info {info}) folding the patterns' Jacobian")
        return np.triu(triangle), rss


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
    trust region has collapsed at a poor start (the all-at-once fit on the mismatched
    plant stopped at its start). Instead the callback stops at ``target_rms``,
    or when two consecutive accepted steps each improve ``sqrt(2 F)`` (the RMS command
    error with the ridge) by less than ``rtol``, the second by no more than the first (not
    while the gains grow again), once the RMS is at most half its start (the residual
    network starts with zero weights, where only the weights are visible and the first
    steps gain little each).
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
    from scipy.optimize import least_squares  # here: a run whose networks are cached does not load it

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

