"""Training motions designed for identification, cached by content: a scenario's
``[training] design`` table and ``pycontrol plan`` resolve through here
(:mod:`pycontrol.learning.excitation` designs; this module keys and stores the result).
"""

from __future__ import annotations

from pycontrol.cache import Cache, current, digest, file_digest, locked
from pycontrol.errors import ContourError
from pycontrol.experiment.scenario import Limits, ScenarioError, TrainingMotion
from pycontrol.learning import excitation, excitation_plan
from pycontrol.model.dynamics import NominalModel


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
