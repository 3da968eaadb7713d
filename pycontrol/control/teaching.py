"""Teaching on the plant: drive, collect teaching patterns, refit (paper III.3, IV.2).

Round r drives the plant along every training motion with the current controller (round
0: the starting one: the appendix's network, or the nominal inverse for the gated
residual network), records the actual motion and the applied command as teaching
patterns and refits on all patterns so far. The patterns are taken in the middle of each
hold (the plant sampled at dt/2, see :mod:`pycontrol.learning.patterns` for why); samples
where a joint's torque is saturated are marked invalid for that joint.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

from pycontrol.control.controllers import DEFAULT_DT, DEFAULT_HOLD, Controller, GnnController, ResidualGnn
from pycontrol.control.drive import drive, torque_limits
from pycontrol.learning.patterns import TeachingPatterns, TrainingError
from pycontrol.learning.training import fit


@dataclass
class LearningResult:
    """What teaching produced.

    Attributes
    ----------
    network : the final network.
    rounds : per round, the fit's record (JSON-ready).
    patterns : all teaching patterns collected.
    """

    network: object
    rounds: list[dict]
    patterns: TeachingPatterns

    def summary(self) -> list[dict]:
        return list(self.rounds)


def collect_patterns(controller: Controller, trajectory, *, params: dict | None = None, fmu=None,
                     dt: float = DEFAULT_DT, hold: str = DEFAULT_HOLD, interface: str = "CoSimulation",
                     residual_of=None, source: str = "") -> TeachingPatterns:
    """Drive the plant along ``trajectory`` with ``controller`` and record teaching patterns
    at the hold midpoints.

    Parameters
    ----------
    controller : the controller in the loop.
    trajectory : a training motion (:class:`pycontrol.motion.trajectory.Trajectory`).
    params : FMU parameters of the actual plant.
    fmu : an open :class:`pycontrol.plant.Fmu` (or path).
    dt, hold, interface : hold period [s], hold rule, FMU interface (:func:`drive`).
    residual_of : a nominal model, to make the patterns' target the applied command minus
        its inverse dynamics of the actual motion (a residual network); None: the command.
    """
    from pycontrol import plant

    owner = fmu if isinstance(fmu, plant.Fmu) else plant.Fmu(fmu)
    try:
        run = drive(controller, trajectory, params=params, fmu=owner, dt=dt, hold=hold, interface=interface,
                    substeps=2)
        tau_max = torque_limits(owner, params)
    finally:
        if owner is not fmu:
            owner.close()
    patterns = TeachingPatterns.from_plant(run.midpoints, tau_max=tau_max, source=source)
    if residual_of is not None:
        nominal_u = residual_of.inverse(patterns.q, patterns.qd, patterns.qdd)["u"]
        patterns = replace(patterns, u=patterns.u - nominal_u, source=f"{source} (residual)")
    return patterns


def teach(start, motions, *, refit: Callable, controller_for: Callable, rounds: int = 1, params: dict | None = None,
          fmu=None, dt: float = DEFAULT_DT, hold: str = DEFAULT_HOLD, interface: str = "CoSimulation",
          residual_of=None, first_patterns: TeachingPatterns | None = None, accumulate: bool = True) -> LearningResult:
    """Collect teaching patterns on the plant and refit, ``rounds`` times.

    Parameters
    ----------
    start : the starting network (or None, if ``controller_for`` takes it).
    motions : the training motions (trajectories); each round drives them all.
    refit : ``(network, patterns) -> (network, record dict)``, the fit.
    controller_for : ``network -> Controller`` driving the plant in a round.
    rounds : collect/refit rounds (>= 1).
    params, fmu, dt, hold, interface, residual_of : see :func:`collect_patterns`.
    first_patterns : round 0's patterns when already collected with ``start`` (the
        training stage shares them between fits that start alike).
    accumulate : refit on all patterns so far (True) or on the round's only.
    """
    from pycontrol import plant

    if not (isinstance(rounds, int) and rounds >= 1):
        raise TrainingError(f"rounds = {rounds!r}: must be an integer >= 1")
    motions = list(motions)
    if not motions:
        raise TrainingError("no training motion")
    owner = fmu if isinstance(fmu, plant.Fmu) else plant.Fmu(fmu)
    network, collected, records = start, None, []
    try:
        for r in range(rounds):
            if r == 0 and first_patterns is not None:
                new = first_patterns
            else:
                controller = controller_for(network)
                new = None
                for i, motion in enumerate(motions):
                    part = collect_patterns(controller, motion, params=params, fmu=owner, dt=dt, hold=hold,
                                            interface=interface, residual_of=residual_of,
                                            source=f"round {r}, motion {i}")
                    new = part if new is None else new.concatenate(part)
            collected = new if collected is None or not accumulate else collected.concatenate(new)
            network, record = refit(network, collected)
            records.append(record)
    finally:
        if owner is not fmu:
            owner.close()
    return LearningResult(network=network, rounds=records, patterns=collected)


def learn(network, trajectory, *, params: dict | None = None, rounds: int = 2, fmu=None, dt: float = DEFAULT_DT,
          hold: str = DEFAULT_HOLD, interface: str = "CoSimulation", accumulate: bool = True, residual: bool = False,
          first_patterns: TeachingPatterns | None = None, **fit_options) -> LearningResult:
    """The paper's training of a :class:`~pycontrol.learning.network.GaussianNetwork` on
    the plant along ``trajectory`` (one motion or a list): :func:`teach` with
    :func:`pycontrol.learning.training.fit` (``fit_options``) and the network in the loop
    (:class:`~pycontrol.control.controllers.GnnController`, or
    :class:`~pycontrol.control.controllers.ResidualGnn` for a ``residual`` network trained
    on the nominal inverse's residual)."""
    def refit(net, patterns):
        result = fit(net, patterns, **fit_options)
        return result.network, result.summary()

    kind = ResidualGnn if residual else GnnController
    motions = trajectory if isinstance(trajectory, (list, tuple)) else [trajectory]
    learned = teach(network, motions, refit=refit, controller_for=lambda net: kind(network=net), rounds=rounds,
                    params=params, fmu=fmu, dt=dt, hold=hold, interface=interface,
                    residual_of=network.nominal if residual else None, first_patterns=first_patterns,
                    accumulate=accumulate)
    learned.network = learned.network.with_joints(learned.network.joints, rounds=rounds)
    return learned
