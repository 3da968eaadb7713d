"""The command hold: a continuous command along a trajectory turned into the commands a
servo holds over each period (the plant's sample and hold, :mod:`pycontrol.plant.result`).

:func:`hold_quadrature` gives the nodes and weights of a hold rule on the trajectory's
hold grid (:meth:`~pycontrol.motion.trajectory.Trajectory.grid`), with the command at
them; :meth:`HoldQuadrature.apply` sums them into :class:`HeldCommand` ``u[k]``;
:func:`hold_average` does both for the default rule. The first level of the adaptive rule
samples the trajectory through :meth:`~pycontrol.motion.trajectory.Trajectory.at_nodes`,
so every controller driven along one trajectory shares those samples.

Units: t [s], u [rad]; arrays (N,) and (N, 2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pycontrol.motion.paths import positive
from pycontrol.motion.trajectory import Trajectory, TrajectoryError, TrajectorySample


@dataclass(frozen=True)
class HeldCommand:
    """Position commands for a servo that holds each over one period.

    Attributes
    ----------
    t : (N,) [s], hold instants ``k dt``; ``u[k]`` is held over ``[t[k], t[k+1])``
    u : (N, 2) [rad]
    """

    t: np.ndarray
    u: np.ndarray


#: The hold rules of :func:`hold_quadrature`.
HOLD_RULES = ("average", "midpoint", "start")


@dataclass(frozen=True)
class HoldQuadrature:
    """The nodes and weights that turn a continuous command into held ones::

        u[k] = sum of weight[m] * u_c(time[m]) over the nodes m of hold k, in node order

    (:meth:`apply`; the controller FMU sums the same products in the same order, see
    :mod:`pycontrol.export.controller_fmu`).

    Attributes
    ----------
    t : (N,) [s], the hold instants ``k dt`` (:meth:`Trajectory.grid`).
    dt : [s], the hold period.
    rule : the hold rule (:data:`HOLD_RULES`).
    time : (M,) [s], the nodes by hold, in time order; hold k's are ``time[start[k]:start[k+1]]``.
    weight : (M,) [1], the weights (each hold's add up to 1).
    start : (N+1,) int, the first node of every hold, and M.
    sample : the trajectory at the nodes (:class:`TrajectorySample`, order 2).
    values : (M, 2) [rad], the continuous command at the nodes, as evaluated to choose them.
    """

    t: np.ndarray
    dt: float
    rule: str
    time: np.ndarray
    weight: np.ndarray
    start: np.ndarray
    sample: TrajectorySample
    values: np.ndarray

    @property
    def hold(self) -> np.ndarray:
        """(M,) int, the hold each node belongs to."""
        return np.repeat(np.arange(self.t.size), np.diff(self.start))

    def apply(self, values=None) -> HeldCommand:
        """The held commands from the continuous command's ``values`` (M, 2) [rad] at the
        nodes (default :attr:`values`)."""
        values = self.values if values is None else np.asarray(values, float)
        if values.shape != (self.time.size, 2):
            raise TrajectoryError(f"values must be ({self.time.size}, 2), one row per node, got {values.shape}")
        total = np.zeros((self.t.size, 2))
        np.add.at(total, self.hold, self.weight[:, None] * values)  # from 0.0, in node order
        return HeldCommand(t=self.t, u=total)


def hold_quadrature(traj: Trajectory, command, *, dt: float, rule: str = "average", nodes: int = 4,
                    tolerance: float = 1e-13, depth: int = 12) -> HoldQuadrature:
    """The nodes and weights of a hold rule on the grid :meth:`Trajectory.grid` ``(dt)``,
    with ``command`` evaluated at them.

    * ``"average"``: ``u[k]`` = mean of ``command`` over ``[t_k, t_{k+1}]``. Gauss-Legendre
      with ``nodes`` and ``2 nodes`` points on each smooth piece (split at the time law's
      switch times, where qdd jumps), bisected up to ``depth`` times where the two differ
      by more than ``tolerance`` [rad] per unit of the hold (the smoothed Coulomb sign
      switches within a fraction of a millisecond where a joint starts or reverses); the
      nodes are the finer rule's on the final pieces. ``command`` decides where to bisect.
    * ``"midpoint"``: one node per hold, at ``t_k + dt/2``, weight 1.
    * ``"start"``: one node per hold, at ``t_k``, weight 1 (the naive rule).

    Parameters
    ----------
    command : callable ``(TrajectorySample) -> (M, 2)`` [rad], the continuous command.
    dt : command (hold) period [s], e.g. 1e-3.
    rule : one of :data:`HOLD_RULES`.
    """
    dt = positive(dt, "dt", TrajectoryError)
    if rule not in HOLD_RULES:
        raise TrajectoryError(f"rule must be one of {HOLD_RULES}, not {rule!r}")
    t = traj.grid(dt)

    def evaluate(time, key=None):
        x = traj(time, order=2) if key is None else traj.at_nodes(key, time)
        return x, np.asarray(command(x), float).reshape(time.size, 2)

    if rule != "average":
        time = t + (0.5 * dt if rule == "midpoint" else 0.0)
        sample, values = evaluate(time)
        return HoldQuadrature(t=t, dt=dt, rule=rule, time=time, weight=np.ones(t.size),
                              start=np.arange(t.size + 1), sample=sample, values=values)
    coarse_rule, fine_rule = (np.polynomial.legendre.leggauss(n) for n in (nodes, 2 * nodes))
    # hold k is [t_k, t_{k+1}] (t_k + dt may differ from t_{k+1} by an ulp: no sliver pieces)
    bounds = np.append(t, t[-1] + dt)
    width = np.diff(bounds)  # of each hold, as the grid's rounding has it
    cut = np.unique(np.concatenate([traj.law.switch_times, bounds]))
    hold = np.clip(np.searchsorted(t, cut[:-1], side="right") - 1, 0, len(t) - 1)
    lo, hi = cut[:-1], cut[1:]
    keep = hi > lo
    lo, hi, hold = lo[keep], hi[keep], hold[keep]

    def on_pieces(lo, hi, hold, rule):
        """Nodes (P, n) [s] and weights (P, n) [1] of a rule on the pieces [lo, hi] (whose
        holds are ``hold``), as fractions of the hold."""
        x_rule, w_rule = rule
        mid, half = (lo + hi) / 2, (hi - lo) / 2
        return mid[:, None] + half[:, None] * x_rule[None], w_rule[None] * (half / width[hold])[:, None]

    def integral(time, weight, key=None):
        x, u = evaluate(time.ravel(), key)
        return np.einsum("pn,pnj->pj", weight, u.reshape(*time.shape, 2)), x, u

    done_parts = []  # per level: node times, weights, trajectory sample, command values
    for level in range(depth + 1):  # bisect the pieces where the rule and one twice as fine disagree
        # the first level's nodes depend on the trajectory and dt alone: sampled once for all
        # the controllers driven along it (the deeper ones depend on where each command bends)
        first = ("hold", dt, nodes) if level == 0 else None
        time, weight = on_pieces(lo, hi, hold, fine_rule)
        accurate, x, u = integral(time, weight, first and (*first, "fine"))
        if level < depth:
            coarse = integral(*on_pieces(lo, hi, hold, coarse_rule), first and (*first, "coarse"))[0]
            done = np.all(np.abs(accurate - coarse) <= tolerance * ((hi - lo) / width[hold])[:, None], axis=1)
        else:
            done = np.ones(lo.size, bool)
        at = np.flatnonzero(np.repeat(done, fine_rule[0].size))
        done_parts.append((time.ravel()[at], weight.ravel()[at], TrajectorySample.concatenate([x], at), u[at],
                           np.repeat(hold, fine_rule[0].size)[at]))
        lo, hi, hold = lo[~done], hi[~done], hold[~done]
        if lo.size == 0:
            break
        mid = (lo + hi) / 2
        lo, hi, hold = np.concatenate([lo, mid]), np.concatenate([mid, hi]), np.concatenate([hold, hold])
    time, node_hold = (np.concatenate([p[i] for p in done_parts]) for i in (0, 4))
    order = np.lexsort((time, node_hold))  # by hold, then time
    return HoldQuadrature(t=t, dt=dt, rule=rule, time=time[order],
                          weight=np.concatenate([p[1] for p in done_parts])[order],
                          start=np.searchsorted(node_hold[order], np.arange(t.size + 1)),
                          sample=TrajectorySample.concatenate([p[2] for p in done_parts], order),
                          values=np.concatenate([p[3] for p in done_parts])[order])


def hold_average(traj: Trajectory, command, *, dt: float, **quadrature) -> HeldCommand:
    """A continuous command averaged over each hold: ``u[k]`` = mean of ``command`` over
    ``[t_k, t_k + dt]``, on the grid :meth:`Trajectory.grid` (:func:`hold_quadrature`,
    rule ``"average"``, whose options ``quadrature`` takes).

    The servo is linear in ``u``, so the held value delivers the continuous command's
    impulse over every hold: no half-period lag, and a torque jump inside a hold is shared
    in proportion instead of being advanced or delayed. (Evaluating at ``t_k`` leaves an
    error floor near 0.004 mm on the paper's circle; at ``t_k + dt/2`` it is removed where
    ``u`` is smooth but not across a jump.)

    Parameters
    ----------
    command : callable ``(TrajectorySample) -> (M, 2)`` [rad], the continuous command.
    dt : command (hold) period [s], e.g. 1e-3.
    """
    return hold_quadrature(traj, command, dt=dt, rule="average", **quadrature).apply()
