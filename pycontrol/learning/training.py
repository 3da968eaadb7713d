"""Training of the Gaussian network on teaching patterns (paper IV.2): one interface,
two fits.

:func:`fit` trains each joint's network on its own, on that joint's valid teaching
patterns (:mod:`pycontrol.learning.patterns`), evenly thinned to at most
:data:`DEFAULT_MAX_PATTERNS`, with

* ``method="lm"`` (default): batch Levenberg-Marquardt (:mod:`pycontrol.learning.lm`),
  reproducible bit for bit in any process;
* ``method="backprop"``: the paper's per-pattern gradient descent
  (:mod:`pycontrol.learning.backprop`).

Both fit in a parameter layout of :mod:`pycontrol.learning.joint` (the module docstring
there says why the default, ``"staged"``, is what it is). BLAS runs on one thread during
a fit (``threadpoolctl``): results then do not depend on the machine's thread setting,
and BLAS threads spinning against other work on a busy machine only slow the small
(P x P) products down.

The pattern count was chosen from E_rms on the plant (``pycontrol table1``): Table 1's
cases need about 500 patterns per joint, and with fewer than about 1000 the fits on the
mismatched plant scatter; 2000 keep them consistently well below the nominal inverse's
error.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from pycontrol.learning.backprop import _fit_backprop
from pycontrol.learning.joint import PARAMETERIZATIONS, JointFit, _free_mask
from pycontrol.learning.lm import (DEFAULT_LM_EVALUATIONS, DEFAULT_LM_RTOL, DEFAULT_LM_TARGET_RMS, DEFAULT_RIDGE,
                                   _chain, _fit_lm)
from pycontrol.learning.network import GaussianNetwork, GnnError
from pycontrol.learning.patterns import TeachingPatterns, TrainingError

METHODS = ("lm", "backprop")
#: Patterns per joint a fit uses at most (evenly thinned in time): the patterns of a
#: smooth trajectory sampled at 1 ms are highly redundant.
DEFAULT_MAX_PATTERNS = 2000
#: A fit needs at least this many patterns per fitted parameter of a joint.
MIN_PATTERNS_PER_PARAMETER = 2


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


def unconverged(rounds) -> list[str]:
    """Where the fits of a controller's rounds of fit summaries (as ``summary.json``'s
    ``training`` lists them) stopped without converging: one ``"round R, joint J: message"``
    (or ``"round R: message"``) per fit whose ``converged`` is false."""
    out = []

    def walk(item, where: str) -> None:
        if isinstance(item, dict):
            if item.get("converged") is False:
                out.append(f"{where}: {item.get('message') or 'not converged'}")
            for key, value in item.items():
                if key == "joints" and isinstance(value, list):
                    for j, joint in enumerate(value, 1):
                        walk(joint, f"{where}, joint {j}")
                elif isinstance(value, (dict, list)):
                    walk(value, where)
        elif isinstance(item, list):
            for value in item:
                walk(value, where)

    for r, fit in enumerate(rounds or [], 1):
        walk(fit, f"round {r}")
    return out


def _pattern_mask(patterns: TeachingPatterns, j: int, min_speed: float) -> np.ndarray:
    mask = patterns.valid[:, j]
    return mask & (np.abs(patterns.qd[:, j]) >= min_speed) if min_speed > 0 else mask


def _check_count(count: int, parameters: int, joint: int, min_speed: float) -> None:
    need = MIN_PATTERNS_PER_PARAMETER * parameters
    if count < need:
        extra = " (unsaturated" + (f", |qd{joint}| >= {min_speed} rad/s)" if min_speed > 0 else ")")
        raise TrainingError(f"joint {joint}: {count} teaching pattern(s){extra} for {parameters} "
                            f"parameters; need at least {need} ({MIN_PATTERNS_PER_PARAMETER} per parameter)")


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
        one for backprop: the paper updates its own parameters). See :mod:`pycontrol.learning.joint`.
    min_speed : drop a joint's patterns where its |qd| is below this [rad/s]: useful when
        the friction input uses the exact sgn while the plant's Coulomb friction is smooth
        (a few times its smoothing velocity,
        :data:`pycontrol.experiment.stages.EXACT_SIGN_MIN_SPEED`); not needed, and a loss of
        the low-speed friction to learn, when the input is regularized like the plant.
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


def rms_error(network: GaussianNetwork, patterns: TeachingPatterns) -> np.ndarray:
    """RMS of ``network(Z(actual motion)) - u_applied`` per joint, (2,) [rad]."""
    u = network.command(patterns.q, patterns.qd, patterns.qdd)
    return np.sqrt(np.mean((u - patterns.u) ** 2, axis=0))
