"""One joint's network as a fit sees it: parameter layouts, the per-pattern model, and
the record of a fit (shared by :mod:`pycontrol.learning.lm` and
:mod:`pycontrol.learning.backprop`).

Conditioning (the deliberate treatment): in the paper's parameters ``(mu, sigma, h, w)``
the fit is singular by construction (scaling ``sigma_t`` together with row and column t
of ``h`` leaves eq. 16 unchanged), the appendix's huge neutral sigma leaves the neutral
means, deviations and cross terms nearly invisible, and the patterns lie on one curve in
the 5-D input space: the column-scaled Jacobian is numerically singular in every layout
we tried. A free fit of all 26 numbers per unit ends with negative sigma and indefinite
h (the fits raise :class:`pycontrol.learning.patterns.TrainingError` then). What we do:

1. Scaled coordinates ``z~ = z / Z_max`` and, per unit, ``theta = [mu~ (n), vech(L), w]``
   with the precision ``P~ = L L^T``, ``d = |L^T (z~ - mu~)|^2`` ("cholesky"): 21 numbers
   per unit, no redundancy, h positive semi-definite by construction. Back in the
   paper's form ``sigma_t = Z_max,t / sqrt(P~_tt)`` and ``h = diag(sigma~) P~ diag(sigma~)``,
   a correlation matrix (unit diagonal).
2. A ridge toward the starting network, ``ridge * sum(((theta - theta0) / scale)^2)``
   added to the mean squared error (:data:`pycontrol.learning.lm.DEFAULT_RIDGE`): the
   directions the patterns do not see stay where the appendix put them. This is what
   makes the fit work: without it every layout fits the ideal patterns far worse, and the
   paper's own layout ends in an invalid network.
3. Staged ("staged", the default): first only each unit's own element (its mean and
   precision, and its weight: "additive", 3 numbers per unit, the network stays a sum of
   one-input sub-networks), then all 21 from there, the ridge now holding the additive
   solution.

The staged fit is the best of these on Table 1's circles and stays the default for the
paper's cases. On a plant the nominal model gets wrong the additive network alone cannot
hold the Stribeck friction near zero speed, the staged fit's result there is sensitive to
where it stops, and the all-at-once fit (``"cholesky"``, ``gnn_fc_cholesky``) is the
better choice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from pycontrol.learning.network import JointNetwork
from pycontrol.learning.patterns import TrainingError

PARAMETERIZATIONS = ("staged", "additive", "cholesky", "diagonal", "paper")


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
    different results from run to run; the virtual machine is slower and reproducible.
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


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(r))))
