"""Teaching on the plant: drive, collect teaching patterns, refit (paper III.3, IV.2).

Round r drives the plant along the training trajectory with the current network (round
0: the one given, normally the appendix initialization), records the actual motion and
the applied command as teaching patterns and refits (:func:`pycontrol.learning.fit.fit`).
The patterns are taken in the middle of each hold (the plant sampled at dt/2, see
:mod:`pycontrol.learning.fit` for why); samples where a joint's torque is saturated are
marked invalid for that joint.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from pycontrol.control.controllers import DEFAULT_DT, DEFAULT_HOLD, GnnController, ResidualGnn
from pycontrol.control.drive import drive, torque_limits
from pycontrol.learning.fit import TeachingPatterns, TrainingError, TrainingResult, fit
from pycontrol.learning.network import GaussianNetwork


@dataclass
class LearningResult:
    """A network trained on the plant in collect/refit rounds.

    Attributes
    ----------
    network : the final network.
    rounds : the fit of each round (round 0 from the patterns of the network given).
    patterns : all teaching patterns collected.
    """

    network: GaussianNetwork
    rounds: list[TrainingResult]
    patterns: TeachingPatterns

    def summary(self) -> list[dict]:
        return [r.summary() for r in self.rounds]


def collect_patterns(network: GaussianNetwork, trajectory, *, params: dict | None = None, fmu=None,
                     dt: float = DEFAULT_DT, hold: str = DEFAULT_HOLD, interface: str = "CoSimulation",
                     residual: bool = False, source: str = "") -> TeachingPatterns:
    """Drive the plant along ``trajectory`` with ``network`` and record teaching patterns
    at the hold midpoints.

    Parameters
    ----------
    network : the network in the loop (:class:`~pycontrol.control.controllers.GnnController`,
        or :class:`~pycontrol.control.controllers.ResidualGnn` when ``residual``).
    trajectory : the training trajectory (:class:`pycontrol.motion.trajectory.Trajectory`).
    params : FMU parameters of the actual plant.
    fmu : an open :class:`pycontrol.plant.Fmu` (or path).
    dt, hold, interface : hold period [s], hold rule, FMU interface (:func:`drive`).
    residual : the patterns' target is the applied command minus the nominal inverse
        dynamics of the actual motion (a residual network, beyond the paper).
    """
    from pycontrol import plant

    kind = ResidualGnn if residual else GnnController
    owner = fmu if isinstance(fmu, plant.Fmu) else plant.Fmu(fmu)
    try:
        run = drive(kind(network=network), trajectory, params=params, fmu=owner, dt=dt, hold=hold,
                    interface=interface, substeps=2)
        tau_max = torque_limits(owner, params)
    finally:
        if owner is not fmu:
            owner.close()
    patterns = TeachingPatterns.from_plant(run.midpoints, tau_max=tau_max, source=source)
    if residual:
        nominal_u = network.nominal.inverse(patterns.q, patterns.qd, patterns.qdd)["u"]
        patterns = replace(patterns, u=patterns.u - nominal_u, source=f"{source} (residual)")
    return patterns


def learn(network: GaussianNetwork, trajectory, *, params: dict | None = None, rounds: int = 2,
          fmu=None, dt: float = DEFAULT_DT, hold: str = DEFAULT_HOLD, interface: str = "CoSimulation",
          accumulate: bool = True, residual: bool = False, first_patterns: TeachingPatterns | None = None,
          **fit_options) -> LearningResult:
    """Collect teaching patterns on the plant and fit, ``rounds`` times.

    Round r drives the plant along ``trajectory`` with the current network, records the
    patterns (:func:`collect_patterns`) and refits from the current network on all
    patterns so far (``accumulate``) or on this round's only.

    Parameters
    ----------
    network : the starting network.
    trajectory : the training trajectory.
    params : FMU parameters of the actual plant.
    rounds : collect/refit rounds (>= 1).
    fmu : an open :class:`pycontrol.plant.Fmu` (or path).
    dt, hold, interface : see :func:`collect_patterns`.
    residual : train a residual network (see :func:`collect_patterns`).
    first_patterns : round 0's patterns when already collected with ``network`` (the
        training stage shares them between fits that start from the same network).
    fit_options : passed to :func:`pycontrol.learning.fit.fit`.
    """
    from pycontrol import plant

    if not (isinstance(rounds, int) and rounds >= 1):
        raise TrainingError(f"rounds = {rounds!r}: must be an integer >= 1")
    owner = fmu if isinstance(fmu, plant.Fmu) else plant.Fmu(fmu)
    try:
        collected, results = None, []
        for r in range(rounds):
            if r == 0 and first_patterns is not None:
                new = first_patterns
            else:
                new = collect_patterns(network, trajectory, params=params, fmu=owner, dt=dt, hold=hold,
                                       interface=interface, residual=residual, source=f"round {r}")
            collected = new if collected is None or not accumulate else collected.concatenate(new)
            result = fit(network, collected, **fit_options)
            network = result.network
            results.append(result)
    finally:
        if owner is not fmu:
            owner.close()
    return LearningResult(network=network.with_joints(network.joints, rounds=rounds),
                          rounds=results, patterns=collected)
