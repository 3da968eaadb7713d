"""The paper's fit of one joint's network (``method="backprop"`` of
:func:`pycontrol.learning.training.fit`).

Per-pattern gradient descent on ``e^2 / 2`` (the paper's learning rate: 0.001) in the
paper's own parameters (layout ``"paper"`` of :mod:`pycontrol.learning.joint`), epoch
after epoch until the RMS error changes by less than ``rtol`` per epoch. The per-pattern
loop runs inside CasADi (``Function.fold`` of one step over the epoch's patterns);
``bench/training.py`` compares it with the batch fit (:mod:`pycontrol.learning.lm`).
"""

from __future__ import annotations

import math
import time
from functools import lru_cache

import casadi as ca
import numpy as np

from pycontrol.learning.joint import JointFit, _model, _Residuals, _rms
from pycontrol.learning.network import GnnError, JointNetwork
from pycontrol.learning.patterns import TrainingError

#: Backpropagation is declared diverging when its RMS exceeds this multiple of the start.
DIVERGENCE_FACTOR = 10.0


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
