"""From validated scenario tables to the library's objects (paths, models, trajectories).

The scenario schema (:mod:`pycontrol.scenario`) checks types and ranges; these builders
construct the objects and turn their refusals (a degenerate polyline, an unreachable
point, limits that admit no motion) into scenario problems naming the key.
"""

from __future__ import annotations

from pathlib import Path as FilePath

import numpy as np

from pycontrol import paths
from pycontrol.dynamics import PAPER_PARAMETERS, NominalModel
from pycontrol.errors import ContourError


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
    """The geometric path of a scenario path table (see :mod:`pycontrol.scenario`).

    ``a_c_max`` [m/s^2] (from ``[limits]``) is used by corner rule 1 (``v_t_min``)."""
    if spec.kind == "circle":
        return paths.Circle(spec.centre, spec.radius, direction=spec.direction, start_angle=spec.start_angle)
    if spec.kind == "training_curve":
        return paths.TrainingCurve(spec.centre, spec.radius, harmonic=spec.harmonic)
    points = spec.points if spec.kind == "polyline" else read_points_csv(base_dir / spec.file)
    corner = spec.corner
    if corner.eps_max is not None:
        return paths.RoundedPolyline(points, eps_max=corner.eps_max)
    return paths.RoundedPolyline(points, a_c_max=a_c_max, v_t_min=corner.v_t_min)


def nominal_model(scenario) -> NominalModel:
    """The controller's model: the plant's (or the paper's) values, then the overrides."""
    if scenario.nominal.base == "plant":
        base = {k: v for k, v in scenario.plant.items() if k in PAPER_PARAMETERS}
    else:
        base = {}
    return NominalModel({**base, **scenario.nominal.parameters})


def path_problems(spec, key: str, *, source: str, base_dir: FilePath, a_c_max: float | None,
                  kinematics) -> list[str]:
    """Build the path of ``spec`` and check it is reachable; problems as scenario lines."""
    try:
        path = build_path(spec, base_dir=base_dir, a_c_max=a_c_max)
    except (ContourError, ValueError, OSError) as exc:
        return [f"{source}: {key}: {exc}"]
    try:
        if spec.kind == "polyline":
            kinematics.check_reachable(spec.points, what="point")
        kinematics.check_reachable(path.extreme_points(), what="path point")
    except ContourError as exc:
        return [f"{source}: {key}: {exc}"]
    return []

