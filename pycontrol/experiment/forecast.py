"""Forecasts of a scenario before any plant run, in seconds: what the validated scenario
will do that it did not say (issue 22).

* :func:`torque_findings`: the torque the planned trajectory needs, against the plant's
  limits. The fixed-period and raw laws time the path without looking at the torque (the
  paper and optimal laws plan within ``limits.tau_max``), so their trajectory may ask the
  motors for more than they give: the plant then saturates and the contour is lost. The
  torque is the controller's nominal model's inverse dynamics
  (:meth:`pycontrol.model.dynamics.NominalModel.inverse`) along the objective trajectory
  sampled at the command period (under the raw law, the accelerations are the sampled
  speeds' differences, so that a sharp corner's jump of speed is taken within one
  hold, as a controller commanding it asks); a peak beyond a joint's limit is an error, or a warning
  with ``limits.saturation = "warn"``.
* :func:`ignored_keys`: keys the scenario gives that its time law does not read
  (warnings).

Each finding is ``(level, line)``, ``level`` ``"error"`` or ``"warning"``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pycontrol.experiment import builders

#: The laws that do not plan within the torque limits.
UNPLANNED = ("fixed_period", "raw")


def torque_findings(scenario, *, base_dir: Path, fmu_parameters: dict, source: str) -> list[tuple[str, str]]:
    """The joints whose torque the planned trajectory drives beyond the plant's limits.

    Parameters
    ----------
    scenario : a validated scenario.
    base_dir : its folder.
    fmu_parameters : name -> :class:`pycontrol.plant.ParameterInfo` of the FMU in use
        (default values of the parameters the scenario does not set).
    source : the file name used in the lines.
    """
    if scenario.timing.law not in UNPLANNED:
        return []
    defaults = {k: v.start for k, v in fmu_parameters.items()}
    limits = {**defaults, **builders.plant_parameters(scenario)}
    tau_max = np.array([limits["tau_max1"], limits["tau_max2"]], dtype=float)
    model = builders.controller_model(scenario, defaults)
    sample = builders.objective_trajectory(scenario, base_dir=base_dir, model=model).sample(scenario.simulation.hold)
    qdd = sample.qdd
    if scenario.timing.law == "raw":  # a sharp corner is a jump of the speed: the hold that takes it
        qdd = np.gradient(sample.qd, sample.t, axis=0)
    torque = model.inverse(sample.q, sample.qd, qdd)["torque"]
    level = "error" if scenario.limits.saturation == "error" else "warning"
    out = []
    for j in range(2):
        k = int(np.argmax(np.abs(torque[:, j])))
        ratio = abs(torque[k, j]) / tau_max[j]
        if ratio > 1.0:
            fix = ("lengthen timing.period" if scenario.timing.law == "fixed_period" else "lower limits.v_s")
            out.append((level, f"{source}: {level}: timing.law = {scenario.timing.law!r}: the planned trajectory "
                               f"needs {ratio:.3g} x the torque limit of joint {j + 1} ({abs(torque[k, j]):.4g} N.m "
                               f"at t = {sample.t[k]:.4g} s, tau_max{j + 1} = {tau_max[j]:g} N.m): the plant will "
                               f"saturate; {fix}, or plan within the limits (law = 'paper' or 'optimal')"
                               + ("" if level == "warning" else ", or set limits.saturation = 'warn' to run it "
                                                                "anyway")))
    return out


def ignored_keys(scenario, *, source: str) -> list[tuple[str, str]]:
    """Notes and warnings for keys the scenario sets that do not take effect: ``[plant]``
    parameters the controllers' model does not have (a note: the plant has them, the
    controllers do not see them); ``timing.period``
    with a law other than ``fixed_period``; ``[limits]`` keys other than ``tau_max`` (the
    plant's saturation) and ``saturation`` with the fixed-period law, and those the raw law
    does not read (all but ``v_s``), unless a training motion is timed under ``[limits]``."""
    from pycontrol.experiment.tables import nominal_package, plant_parameters_unseen, unseen_note

    law, out = scenario.timing.law, []
    unseen = plant_parameters_unseen(scenario)
    if unseen:
        out.append(("note", f"{source}: {unseen_note(unseen, nominal_package(scenario))}"))
    if law != "fixed_period" and "period" in scenario.timing.model_fields_set:
        out.append(("warning", f"{source}: warning: timing.period = {scenario.timing.period!r}: ignored by "
                               f"law = {law!r} (only fixed_period has a lap time)"))
    motions = [] if scenario.training is None else scenario.training.motions
    if any(m.law != "fixed_period" or (m.test_motion and law != "fixed_period") for m in motions):
        return out  # [limits] times a training motion
    used = {"fixed_period": {"tau_max", "saturation"}, "raw": {"tau_max", "saturation", "v_s"}}.get(law)
    if used is not None:
        for key in sorted(scenario.limits.model_fields_set - used):
            out.append(("warning", f"{source}: warning: limits.{key} = {getattr(scenario.limits, key)!r}: ignored by "
                                   f"law = {law!r}" + (" (it times the path by timing.period)"
                                                       if law == "fixed_period" else
                                                       " (sharp corners at limits.v_s)")))
    return out
