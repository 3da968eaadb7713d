"""From validated scenario tables to the library's objects (paths, models, trajectories).

The scenario schema (:mod:`pycontrol.experiment.scenario`) checks types and ranges; these builders
construct the objects and turn their refusals (a degenerate polyline, an unreachable
point, limits that admit no motion) into scenario problems naming the key.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path as FilePath

import numpy as np

from pycontrol.cache import file_digest
from pycontrol.errors import ContourError
from pycontrol.model.dynamics import NominalModel
from pycontrol.model.kinematics import ArmKinematics
from pycontrol.motion import paths, polylines, trajectory
from pycontrol.motion.phase_plane import Limits


def read_points_csv(file: FilePath) -> np.ndarray:
    """Points (N, 2) [m] from a CSV of two columns x, y, with or without a header line;
    ``#`` starts a comment.

    Raises ValueError with the line that is wrong.
    """
    rows, seen_text = [], False
    with open(file, encoding="utf-8") as handle:
        for number, line in enumerate(handle, start=1):
            text = line.split("#", 1)[0].strip()
            if not text:
                continue
            cells = [c.strip() for c in text.split(",")]
            try:
                values = [float(c) for c in cells]
            except ValueError:
                if not seen_text:
                    seen_text = True
                    continue  # the header: the first line that is not a comment
                raise ValueError(f"{file}, line {number}: {text!r} is not two numbers x, y [m]") from None
            seen_text = True
            if len(values) != 2 or not np.all(np.isfinite(values)):
                raise ValueError(f"{file}, line {number}: {text!r} is not two finite numbers x, y [m]")
            rows.append(values)
    if len(rows) < 2:
        raise ValueError(f"{file}: needs at least 2 points, has {len(rows)}")
    return np.array(rows)


def build_path(spec, *, base_dir: FilePath = FilePath("."), a_c_max: float | None = None) -> paths.Path:
    """The geometric path of a scenario path table (see :mod:`pycontrol.experiment.scenario`).

    ``a_c_max`` [m/s^2] (from ``[limits]``) is used by corner rule 1 (``v_t_min``)."""
    if spec.kind == "circle":
        return paths.Circle(spec.centre, spec.radius, direction=spec.direction, start_angle=spec.start_angle)
    if spec.kind == "training_curve":
        return paths.TrainingCurve(spec.centre, spec.radius, harmonic=spec.harmonic)
    points = spec.points if spec.kind == "polyline" else read_points_csv(base_dir / spec.file)
    corner = spec.corner
    if corner.eps_max is not None:
        return polylines.RoundedPolyline(points, eps_max=corner.eps_max)
    return polylines.RoundedPolyline(points, a_c_max=a_c_max, v_t_min=corner.v_t_min)


def nominal_model(scenario) -> NominalModel:
    """The controller's model: the plant's (or the paper's) values, then the overrides.
    The plant's Coulomb regularization is the model's ``sign_smoothing``, not a parameter."""
    if scenario.nominal.base == "plant":
        known = NominalModel().parameters  # the model's: not the regularization, nor the initial state
        base = {k: v for k, v in scenario.plant.items() if k in known}
    else:
        base = {}
    return NominalModel({**base, **scenario.nominal.parameters})


def path_problems(spec, key: str, *, source: str, base_dir: FilePath, a_c_max: float | None,
                  kinematics) -> list[str]:
    """Build the path of ``spec`` and check it is reachable; every problem as a scenario
    line: the corner points out of reach and the path's own refusal (a corner arc that
    does not fit) both. Points that would be reachable in millimetres are said to be
    millimetres, in one line."""
    out, points = [], None
    if spec.kind in ("polyline", "csv"):
        try:
            points = np.asarray(spec.points if spec.kind == "polyline" else read_points_csv(base_dir / spec.file),
                                dtype=float)
        except (ValueError, OSError) as exc:
            return [f"{source}: {key}: {exc}"]
        try:
            kinematics.check_reachable(points, what="point")
        except ContourError as exc:
            if _reachable(kinematics, points * 1e-3):
                where = f"{key}.file = {spec.file!r}" if spec.kind == "csv" else f"{key}.points"
                return [f"{source}: {where}: the points look like millimetres (largest |x|, |y| = "
                        f"{np.abs(points).max():.4g}; the arm reaches {kinematics.l1 + kinematics.l2:.4g} m): "
                        "give them in metres"]
            out.append(f"{source}: {key}: {exc}")
    try:
        path = build_path(spec, base_dir=base_dir, a_c_max=a_c_max)
    except (ContourError, ValueError, OSError) as exc:
        return out + [f"{source}: {key}: {exc}"]
    if not out:  # the arcs and lines between reachable corners
        try:
            kinematics.check_reachable(path.extreme_points(), what="path point")
        except ContourError as exc:
            out.append(f"{source}: {key}: {exc}")
    return out


def _reachable(kinematics, points) -> bool:
    try:
        kinematics.check_reachable(points)
    except ContourError:
        return False
    return True


def plant_parameters(scenario) -> dict[str, float]:
    """FMU parameters of the actual plant: ``[plant]``, with ``limits.tau_max`` as the
    saturation unless ``[plant]`` sets it."""
    tau = scenario.limits.tau_max
    return {"tau_max1": tau[0], "tau_max2": tau[1], **scenario.plant}


def controller_model(scenario, defaults: dict[str, float]) -> NominalModel:
    """The controller's nominal model, its Coulomb sgn as ``nominal.sign_smoothing`` says
    ('plant': the plant's own ``v_fric``, from ``[plant]`` or the FMU's default value in
    ``defaults``, name -> value)."""
    smoothing = scenario.nominal.sign_smoothing
    if smoothing == "plant":
        smoothing = float(scenario.plant.get("v_fric", defaults["v_fric"]))
    return replace(nominal_model(scenario), sign_smoothing=float(smoothing))


def motion_trajectory(spec, *, law: str, period: float | None, limits, hold: float, base_dir: FilePath,
                      model: NominalModel):
    """A motion: path table ``spec`` timed by ``law`` (``fixed_period`` with ``period``, or
    ``paper``, ``optimal``, ``raw`` under the ``[limits]`` table ``limits``; a hold-aware
    plan uses the command period ``hold``), with the model's kinematics."""
    kin = ArmKinematics.of(model)
    if law == "fixed_period":
        return trajectory.fixed_period(build_path(spec, base_dir=base_dir), period=period, kinematics=kin)
    if law == "raw":
        path = sharp_polyline(spec, base_dir=base_dir)
        path = build_path(spec, base_dir=base_dir) if path is None else path
        return trajectory.constant_speed(path, speed=limits.v_s, kinematics=kin)
    path = build_path(spec, base_dir=base_dir, a_c_max=limits.a_c_max)
    plan = Limits(tau_max=tuple(limits.tau_max), speed=limits.v_s, acceleration=limits.acceleration,
                  torque_rate=limits.torque_rate, command_period=hold if limits.hold_aware else None)
    if law == "paper":
        return trajectory.paper(path, plan, a_c_max=limits.a_c_max, model=model, kinematics=kin)
    return trajectory.optimal(path, plan, model=model, kinematics=kin)


def objective_trajectory(scenario, *, base_dir: FilePath, model: NominalModel):
    """The scenario's objective trajectory: ``[path]`` timed by ``[timing]`` under ``[limits]``."""
    return motion_trajectory(scenario.path, law=scenario.timing.law, period=scenario.timing.period,
                             limits=scenario.limits, hold=scenario.simulation.hold, base_dir=base_dir, model=model)


def sharp_polyline(spec, *, base_dir: FilePath) -> polylines.Polyline | None:
    """The sharp contour of a polyline or CSV path table (None for curves)."""
    if spec.kind == "polyline":
        return polylines.Polyline(spec.points)
    if spec.kind == "csv":
        return polylines.Polyline(read_points_csv(base_dir / spec.file))
    return None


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
        from pycontrol.experiment.plans import designed_motions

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
