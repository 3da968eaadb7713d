"""From validated scenario tables to the library's objects (paths, models, trajectories).

The scenario schema (:mod:`pycontrol.experiment.scenario`) checks types and ranges; these builders
construct the objects and turn their refusals (a degenerate polyline, an unreachable
point, limits that admit no motion) into scenario problems naming the key.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path as FilePath

from pycontrol.cache import file_digest
from pycontrol.experiment.designs import designed_motions
from pycontrol.experiment.tables import build_path, nominal_model, plant_package, sharp_polyline
from pycontrol.model.dynamics import NominalModel
from pycontrol.model.kinematics import ArmKinematics
from pycontrol.motion import trajectory
from pycontrol.motion.phase_plane import Limits


def plant_parameters(scenario) -> dict[str, float]:
    """FMU parameters of the actual plant: ``[plant]``, with ``limits.tau_max`` as the
    saturation unless ``[plant]`` sets it."""
    tau = scenario.limits.tau_max
    return {"tau_max1": tau[0], "tau_max2": tau[1], **scenario.plant.parameters}


def plant_fmu(scenario, *, fmu=None, cache="current", log=None) -> Path:
    """The plant FMU a scenario runs on: ``fmu`` when given (an FMU from elsewhere),
    else the FMU of ``plant.modelica``'s package built into ``cache`` (keyed by the
    package's content; None: a temporary folder; ``"current"``: the caller's cache,
    [current][pycontrol.cache.current])."""
    from pycontrol.cache import current
    from pycontrol.plant import default_fmu
    from pycontrol.plant.fmu_cache import temporary_fmu

    if fmu is not None:
        return FilePath(getattr(fmu, "path", fmu))
    package = plant_package(scenario)
    if cache is None:
        return temporary_fmu(modelica=package, log=log)
    return default_fmu(current() if cache == "current" else cache, modelica=package, log=log)


def plant_parameter_info(scenario, *, fmu=None) -> dict:
    """Name -> [ParameterInfo][pycontrol.plant.parameters.ParameterInfo] of the plant's
    parameters: those of ``fmu`` when given, else those its package declares (its FMU is
    not built for this)."""
    from pycontrol.plant import parameter_info
    from pycontrol.plant.parameters import package_parameter_info

    return parameter_info(fmu) if fmu is not None else package_parameter_info(plant_package(scenario))


def controller_model(scenario, defaults: dict[str, float]) -> NominalModel:
    """The controller's nominal model, its Coulomb sgn as ``nominal.sign_smoothing`` says
    ('plant': the plant's own ``v_fric``, from ``[plant]`` or the FMU's default value in
    ``defaults``, name -> value)."""
    smoothing = scenario.nominal.sign_smoothing
    if smoothing == "plant":
        if "v_fric" not in scenario.plant.parameters and "v_fric" not in defaults:
            from pycontrol.errors import ContourError

            raise ContourError("nominal.sign_smoothing = 'plant': the plant has no parameter v_fric (its Coulomb "
                               "regularization velocity); give nominal.sign_smoothing as a velocity [rad/s] or 0")
        smoothing = float(scenario.plant.parameters.get("v_fric", defaults.get("v_fric")))
    return replace(nominal_model(scenario), sign_smoothing=float(smoothing))


def motion_trajectory(spec, *, law: str, period: float | None, limits, hold: float, base_dir: FilePath,
                      model: NominalModel):
    """A motion: path table ``spec`` timed by ``law`` (``fixed_period`` with ``period``, or
    ``paper``, ``optimal``, ``raw`` under the ``[limits]`` table ``limits``, the first two to
    ``(1 - limits.torque_margin) tau_max``; a hold-aware plan uses the command period
    ``hold``), with the model's kinematics."""
    kin = ArmKinematics.of(model)
    if law == "fixed_period":
        return trajectory.fixed_period(build_path(spec, base_dir=base_dir), period=period, kinematics=kin)
    if law == "raw":
        path = sharp_polyline(spec, base_dir=base_dir)
        path = build_path(spec, base_dir=base_dir) if path is None else path
        return trajectory.constant_speed(path, speed=limits.v_s, kinematics=kin)
    path = build_path(spec, base_dir=base_dir, a_c_max=limits.a_c_max)
    planned = tuple((1.0 - limits.torque_margin) * t for t in limits.tau_max)
    plan = Limits(tau_max=planned, speed=limits.v_s, acceleration=limits.acceleration,
                  torque_rate=limits.torque_rate, command_period=hold if limits.hold_aware else None)
    if law == "paper":
        return trajectory.paper(path, plan, a_c_max=limits.a_c_max, model=model, kinematics=kin)
    return trajectory.optimal(path, plan, model=model, kinematics=kin)


def objective_trajectory(scenario, *, base_dir: FilePath, model: NominalModel):
    """The scenario's objective trajectory: ``[path]`` timed by ``[timing]`` under ``[limits]``."""
    return motion_trajectory(scenario.path, law=scenario.timing.law, period=scenario.timing.period,
                             limits=scenario.limits, hold=scenario.simulation.hold, base_dir=base_dir, model=model)


def training_motions(scenario, *, base_dir: FilePath, model: NominalModel) -> list[tuple[object, dict]]:
    """The training motions of ``[training]`` (its ``path``, the circles of its ``design``, then each of ``motions``), each
    as ``(trajectory, record)``; the record identifies the motion for cache keys."""
    tr, sim = scenario.training, scenario.simulation
    out = []  # none for a log: its samples are the patterns
    if tr.path is not None:
        out.append((motion_trajectory(tr.path, law="fixed_period", period=tr.period, limits=scenario.limits,
                                      hold=sim.hold, base_dir=base_dir, model=model),
                    motion_record(tr.path, base_dir=base_dir, law={"law": "fixed_period", "period": tr.period})))
    motions = list(tr.motions)
    if tr.design is not None:  # circles designed for identification (cached by content)
        motions = designed_motions(scenario, model=model) + motions
    for motion in motions:
        limits = scenario.limits
        if motion.test_motion:
            spec, law, period = scenario.path, scenario.timing.law, scenario.timing.period
        else:
            spec, law, period = motion.path, motion.law, motion.period or tr.period
            limits = limits.model_copy(update={"v_s": motion.v_s}) if motion.v_s else limits
        timing = {"law": law, "period": period if law == "fixed_period" else None}
        if law != "fixed_period":
            timing["limits"] = limits.model_dump()
            timing["hold"] = sim.hold
        out.append((motion_trajectory(spec, law=law, period=period, limits=limits, hold=sim.hold,
                                      base_dir=base_dir, model=model),
                    motion_record(spec, base_dir=base_dir, law=timing)))
    return out


def motion_record(spec, *, base_dir: FilePath, law: dict) -> dict:
    """What identifies a motion built from a path table (for cache keys): the table, the
    SHA-256 of a CSV file's bytes, and the time law ``law``."""
    record = {"path": spec.model_dump(), "law": law}
    if spec.kind == "csv":
        record["file_sha256"] = file_digest(base_dir / spec.file)
    return record


def log_start(scenario=None) -> tuple[NominalModel, tuple[float, ...]]:
    """The start of an identification from logs and its torque limits.

    Parameters
    ----------
    scenario : Scenario, optional
        The scenario whose nominal model is the start and whose ``limits.tau_max`` are the
        limits; None: the Modelica defaults (the Coulomb sign regularized like the plant's).

    Returns
    -------
    tuple
        (the start model, the torque limits (2,) [N.m]).
    """
    from pycontrol.model.dynamics import default_parameters

    defaults = default_parameters()
    if scenario is None:
        return NominalModel(sign_smoothing=defaults["v_fric"]), (defaults["tau_max1"], defaults["tau_max2"])
    return controller_model(scenario, defaults), tuple(scenario.limits.tau_max)
