"""Training plans as the identification sees them.

* :func:`read_plan` reads a training plan file (``scenarios/data/region_plan.toml``'s
  format) into the scenario's :class:`~pycontrol.experiment.scenario.Training` table;
  :func:`plan_samples` builds its motions through the scenario builders
  (:func:`pycontrol.experiment.builders.motion_trajectory`, as a scenario's training does)
  and samples them; :func:`plan_figures` gives the identifiability figures of
  :mod:`pycontrol.learning.excitation` along them.
* Designed plans are :mod:`pycontrol.experiment.designs`'.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from pycontrol.experiment import builders
from pycontrol.experiment.scenario import Limits, ScenarioError, Training, problems_from
from pycontrol.learning import excitation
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


