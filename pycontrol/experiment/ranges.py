"""Range checks before training: does the test motion stay where the networks will know it?

Known from the scenario alone, in seconds, before any plant run or fit: the training
motions and the objective trajectory are built and their network inputs computed with the
controller's nominal model (the desired motions stand for the actual ones, which follow
them to micrometres).

* The paper's networks (``gnn_fc``, ``gnn_nfc``, ...) refuse inputs beyond Z_max
  (``training.z_max_ratio`` x the training motions' largest inputs,
  :class:`pycontrol.control.controllers.GnnController`): a test motion beyond it is a
  problem, an error or a warning as ``controllers.out_of_range`` says. With ``warn`` the
  scenario runs and that controller's entry carries the error.
* Every learned controller's training envelope (:mod:`pycontrol.learning.envelope`) and
  its coverage of the test motion are forecast; the gated network (``gnn``) falls back to
  the nominal inverse outside it, which is said as a note, not a problem.

``pycontrol validate`` prints the findings; ``pycontrol run`` refuses a scenario with an
error among them before training anything.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from pycontrol.experiment import builders, registry
from pycontrol.learning.envelope import FEATURE_WORDS, Envelope
from pycontrol.learning.network import FEATURE_UNITS, FEATURES, features


@dataclass(frozen=True)
class Finding:
    """One finding of the range check: ``level`` is ``"error"``, ``"warning"`` or ``"note"``."""

    level: str
    controller: str
    message: str

    def line(self, source: str) -> str:
        return f"{source}: {self.level}: controllers.compare: {self.controller}: {self.message}"


def range_findings(scenario, *, base_dir: Path, fmu_parameters: dict) -> list[Finding]:
    """The findings for every learned controller of ``scenario`` that trains a network.

    Parameters
    ----------
    scenario : a validated scenario.
    base_dir : its folder.
    fmu_parameters : name -> :class:`pycontrol.plant.ParameterInfo` of the FMU in use
        (its default ``v_fric`` sets the model's Coulomb smoothing).
    """
    learned = [n for n in scenario.controllers.compare if registry.kind(n).learned
               and n not in scenario.controllers.networks]
    if not learned or scenario.training is None:
        return []

    model = builders.controller_model(scenario, {k: v.start for k, v in fmu_parameters.items()})
    hold = scenario.simulation.hold
    test = builders.objective_trajectory(scenario, base_dir=base_dir, model=model).sample(hold)
    if scenario.training.logs:  # the logs' samples are the training motions
        from pycontrol.learning.logs import patterns_from_samples, read_logs

        tr = scenario.training
        training = [patterns_from_samples(s) for s in read_logs([base_dir / name for name in tr.logs],
                                                                 columns=tr.log_columns, units=tr.log_units)]
    else:
        training = [t.sample(hold) for t, _ in builders.training_motions(scenario, base_dir=base_dir, model=model)]
    # the times join consecutive samples into motions, as the trained envelope's patterns are joined
    t_train = np.concatenate([s.t for s in training])
    level = "error" if scenario.controllers.out_of_range == "error" else "warning"
    out = []
    for name in learned:
        recipe = registry.kind(name).network
        if recipe.form == "identified":  # physics: no envelope to leave
            continue
        exact = recipe.form == "paper" and recipe.exact_sign
        feature_model = replace(model, sign_smoothing=0.0) if exact else model
        friction = recipe.form == "gated" or recipe.friction
        inputs = FEATURES if friction else FEATURES[:4]
        z_train = np.concatenate([features(feature_model, s.q, s.qd, s.qdd, friction=friction) for s in training])
        z_test = features(feature_model, test.q, test.qd, test.qdd, friction=friction)
        label = registry.label(name)
        if recipe.form == "paper":
            z_max = scenario.training.z_max_ratio * np.abs(z_train).max(axis=0)
            peak = np.abs(z_test).max(axis=0)
            over = np.argwhere(peak > z_max)
            if over.size:
                j, e = over[0]
                out.append(Finding(level, name, f"{label}: the test motion leaves the network's input range: "
                                   f"the {FEATURE_WORDS[inputs[e]]} of joint {j + 1} reaches {peak[j, e]:.4g} "
                                   f"{FEATURE_UNITS[inputs[e]]}, "
                                   f"Z_max will be {z_max[j, e]:.4g} ({scenario.training.z_max_ratio:g} x the "
                                   "training motions' largest)"))
        coverage = Envelope.of(z_train, inputs, t=t_train).coverage(z_test)
        if coverage.inside < 1.0:
            then = ("the correction holds a little outside, then falls back to the identified model"
                    if recipe.form == "gated" else "the network extrapolates there")
            out.append(Finding("note", name, f"{label}: forecast coverage of the test motion: {coverage.text()}; "
                               f"{then}"))
    return out
