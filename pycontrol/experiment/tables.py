"""What a scenario's tables stand for, built without the scenario's schema: the paths of
its path tables (:func:`build_path`, :func:`sharp_polyline`, a CSV's points) with their
reach checks, and the controller's nominal model (:func:`nominal_model`). The schema's
own checks use them (:mod:`pycontrol.experiment.scenario`), as the builders do
(:mod:`pycontrol.experiment.builders`); nothing here imports either.
"""

from __future__ import annotations

from pathlib import Path as FilePath

import numpy as np

from pycontrol.errors import ContourError
from pycontrol.model.dynamics import NominalModel
from pycontrol.motion import paths, polylines
from pycontrol.plant.package import ModelicaPackage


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


def plant_package(scenario) -> ModelicaPackage:
    """The Modelica package of the scenario's plant (``plant.modelica``, resolved against
    the scenario's folder when it was parsed; the shipped one by default)."""
    return ModelicaPackage.at(scenario.plant.modelica, where="plant.modelica")


def nominal_package(scenario) -> ModelicaPackage:
    """The Modelica package the controllers' model is derived from (``nominal.modelica``;
    the shipped one by default)."""
    return ModelicaPackage.at(scenario.nominal.modelica, where="nominal.modelica")


def _model_folder(package: ModelicaPackage) -> str | None:
    """A package as [NominalModel][pycontrol.model.dynamics.NominalModel]'s ``modelica``."""
    return None if package.is_shipped else str(package.folder)


def plant_parameters_unseen(scenario) -> list[str]:
    """The ``[plant]`` parameters the controllers' model does not have (with
    ``nominal.base = "plant"`` these are the plant's own and the controllers do not see
    them), in the file's order; the torque limits and the initial state are the runner's."""
    if scenario.nominal.base != "plant":
        return []
    declared = {v.name for v in NominalModel(modelica=_model_folder(nominal_package(scenario))).dynamics.parameters}
    return [k for k in scenario.plant.parameters if k not in declared]


def unseen_note(names: list[str], package: ModelicaPackage) -> str:
    """The note for plant parameters ``names`` that the controllers' model (of ``package``)
    does not have."""
    listed = ", ".join(f"plant.{n}" for n in names)
    return (f"note: {listed}: the controllers' model ({package.label()}) has no such parameter, so the controllers do "
            "not see it; derive them from the plant's package with [nominal] modelica = ... to include it")


def nominal_model(scenario) -> NominalModel:
    """The controller's model: derived from ``nominal.modelica``'s package, the plant's
    (or the paper's) values, then the overrides. The plant's Coulomb regularization is the
    model's ``sign_smoothing``, not a parameter; plant parameters the model does not have
    are left out ([plant_parameters_unseen][pycontrol.experiment.tables.plant_parameters_unseen]
    names them)."""
    folder = _model_folder(nominal_package(scenario))
    if scenario.nominal.base == "plant":
        known = NominalModel(modelica=folder).parameters  # the model's: not the regularization, nor the initial state
        base = {k: v for k, v in scenario.plant.parameters.items() if k in known}
    else:
        base = {}
    return NominalModel({**base, **scenario.nominal.parameters}, modelica=folder)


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
    if not out:  # the arcs and lines between reachable corners (each extreme point once)
        extremes = np.unique(np.asarray(path.extreme_points(), dtype=float).reshape(-1, 2).round(9), axis=0)
        try:
            kinematics.check_reachable(extremes, what="path point")
        except ContourError as exc:
            if _reachable(kinematics, extremes * 1e-3):
                return [f"{source}: {key}: the path looks like millimetres (its points reach |x|, |y| = "
                        f"{np.abs(extremes).max():.4g}; the arm reaches {kinematics.l1 + kinematics.l2:.4g} m): "
                        "give its coordinates and sizes in metres"]
            out.append(f"{source}: {key}: {exc}")
    return out


def _reachable(kinematics, points) -> bool:
    try:
        kinematics.check_reachable(points)
    except ContourError:
        return False
    return True


def sharp_polyline(spec, *, base_dir: FilePath) -> polylines.Polyline | None:
    """The sharp contour of a polyline or CSV path table (None for curves)."""
    if spec.kind == "polyline":
        return polylines.Polyline(spec.points)
    if spec.kind == "csv":
        return polylines.Polyline(read_points_csv(base_dir / spec.file))
    return None
