"""Training plans as the identification sees them, and designed ones.

* :func:`read_plan` reads a training plan file (``scenarios/data/region_plan.toml``'s
  format) into the scenario's :class:`~pycontrol.experiment.scenario.Training` table;
  :func:`plan_samples` builds its motions through the scenario builders
  (:func:`pycontrol.experiment.builders.motion_trajectory`, as a scenario's training does)
  and samples them; :func:`plan_figures` gives the identifiability figures of
  :mod:`pycontrol.learning.excitation` along them.
* :func:`designed_motions` resolves a scenario's ``training.design`` table: the excitation
  design under the scenario's limits and model, cached on disk by content
  (:class:`pycontrol.cache.Cache`, kind ``designs``), so a scenario designs once.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from pycontrol.cache import Cache, current, digest, file_digest, locked
from pycontrol.errors import ContourError
from pycontrol.experiment import builders
from pycontrol.experiment.scenario import Limits, ScenarioError, Training, TrainingMotion, problems_from
from pycontrol.learning import excitation, excitation_plan
from pycontrol.model.dynamics import NominalModel


def shipped_region_plan() -> Path:
    """The shipped region training plan (``scenarios/data/region_plan.toml``)."""
    from pycontrol.resources import scenario_dir

    return scenario_dir() / "data" / "region_plan.toml"


def read_plan(path: str | Path) -> Training:
    """A training plan file's ``[training]`` table, validated; raises
    :class:`~pycontrol.experiment.scenario.ScenarioError` naming the file and key."""
    path = Path(path)
    try:
        document = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ScenarioError([f"{path}: cannot read: {exc.strerror or exc}"]) from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ScenarioError([f"{path}: not a TOML file: {exc}"]) from None
    if set(document) != {"training"} or not isinstance(document["training"], dict):
        raise ScenarioError([f"{path}: a training plan holds one [training] table"])
    try:
        return Training.model_validate(document["training"])
    except ValidationError as exc:
        raise ScenarioError(problems_from(exc, str(path), root=Training, prefix=("training",))) from None


def plan_trajectories(training: Training, *, base_dir: Path, model: NominalModel, limits: Limits | None = None,
                      hold: float = 1e-3) -> list:
    """The trajectories of a plan's motions (its ``path``, then ``motions``) built as a
    scenario's training builds them (the test motion excepted: a plan has none)."""
    limits = limits or Limits()
    out = []
    if training.path is not None:
        out.append(builders.motion_trajectory(training.path, law="fixed_period", period=training.period,
                                              limits=limits, hold=hold, base_dir=base_dir, model=model))
    for i, motion in enumerate(training.motions):
        if motion.test_motion:
            raise ScenarioError([f"training.motions[{i}]: a plan's figures need its own paths, not the test motion"])
        lim = limits.model_copy(update={"v_s": motion.v_s}) if motion.v_s else limits
        out.append(builders.motion_trajectory(motion.path, law=motion.law, period=motion.period or training.period,
                                              limits=lim, hold=hold, base_dir=base_dir, model=model))
    return out


def plan_samples(trajectories, rate: float = 100.0):
    """(q, qd, qdd), each (N, 2): the trajectories one after the other, sampled at ``rate`` [Hz]."""
    samples = [t.sample(1.0 / rate) for t in trajectories]
    return tuple(np.concatenate([getattr(s, k) for s in samples]) for k in ("q", "qd", "qdd"))


def plan_figures(training: Training, *, base_dir: Path, model: NominalModel, limits: Limits | None = None,
                 rate: float = 100.0, noise: float = 1e-3) -> excitation.Figures:
    """The identifiability figures (:class:`pycontrol.learning.excitation.Figures`) of a
    plan along its built trajectories sampled at ``rate``."""
    q, qd, qdd = plan_samples(plan_trajectories(training, base_dir=base_dir, model=model, limits=limits), rate)
    return excitation.figures(model, q, qd, qdd, noise=noise)


def design_options(table, limits: Limits, **extra) -> excitation.DesignOptions:
    """The design options of a ``training.design`` table under the scenario's ``[limits]``."""
    return excitation.DesignOptions(region=tuple(table.region), motions=table.motions, seed=table.seed,
                                    reach_beyond=table.reach_beyond, tau_max=tuple(limits.tau_max),
                                    speed_max=limits.v_s, **extra)


def design_key(options: excitation.DesignOptions, model: NominalModel) -> tuple[str, dict]:
    """Cache key (and its record) of a design: the options, the model, the design's code."""
    record = {"format": excitation.FORMAT, "options": options.record(),
              "model": {"parameters": dict(sorted(model.parameters.items())), "sign_smoothing": model.sign_smoothing,
                        "modelica": model.modelica},
              "code": [file_digest(excitation.__file__), file_digest(excitation_plan.__file__)]}
    return digest(record), record


def cached_design(options: excitation.DesignOptions, model: NominalModel, *, cache: Cache | None = None,
                  log=None) -> excitation.Design:
    """:func:`pycontrol.learning.excitation.design`, looked up in / stored into ``cache``
    (default: :class:`pycontrol.cache.Cache`'s folder) by content."""
    cache = current() if cache is None else cache
    key, record = design_key(options, model)
    try:
        with locked(cache, "designs", key):
            found = cache.get_json("designs", key, log=log)
            if found is not None:
                return excitation.Design.from_record(found)
            result = excitation.design(model, options, log=log)
            cache.put_json("designs", key, result.record(), record=record)
            return result
    except OSError:  # no cache folder here (read-only home): design in memory
        return excitation.design(model, options, log=log)


def designed_motions(scenario, *, model: NominalModel, cache: Cache | None = None) -> list[TrainingMotion]:
    """The training motions of a scenario's ``training.design`` (cached, see
    :func:`cached_design`); raises :class:`~pycontrol.experiment.scenario.ScenarioError`
    naming the key when the design is impossible."""
    table = scenario.training.design
    try:
        result = cached_design(design_options(table, scenario.limits), model, cache=cache)
    except ContourError as exc:
        raise ScenarioError([f"training.design: {exc}"]) from None
    return [TrainingMotion.model_validate(m.table()) for m in result.motions]
