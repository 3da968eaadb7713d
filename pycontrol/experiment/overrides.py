"""``--set key=value``: scenario keys overridden by their dotted names, without writing TOML.

The names are those a sweep varies (``plant.D1``, ``timing.period``, ``path.centre[0]``,
...): the same checks and the same setter, :func:`pycontrol.experiment.sweep_spec.set_key`
(one implementation). A value is read as a TOML value (``8.0``, ``true``, ``"gnn"``,
``[0.28, 0.12]``); text that is not one is taken as a string, so ``--set
timing.law=fixed_period`` needs no quotes. An override gives the same scenario as the
key written in the file: the same ``summary.json``, byte for byte.
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from pycontrol.experiment.scenario import Scenario, ScenarioError, parse, read_toml


def parse_value(text: str) -> Any:
    """A ``--set`` value: a TOML value, else the text itself (a bare string)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_assignments(items: Iterable[str] | None) -> dict[str, Any]:
    """``["plant.D1=8", ...]`` -> ``{"plant.D1": 8, ...}``; :class:`ScenarioError` on an
    item without ``=``."""
    out: dict[str, Any] = {}
    problems = []
    for item in items or ():
        name, sep, text = item.partition("=")
        if not sep or not name.strip():
            problems.append(f"--set {item!r}: expected KEY=VALUE (a dotted scenario key, e.g. plant.D1=8.0)")
            continue
        out[name.strip()] = parse_value(text.strip())
    if problems:
        raise ScenarioError(problems)
    return out


def apply(document: dict, overrides: Mapping[str, Any] | None, *, source: str) -> dict:
    """A copy of ``document`` with ``overrides`` (dotted name -> value) set; raises
    :class:`ScenarioError` naming every bad name."""
    from pycontrol.experiment.sweep_spec import _name_problems, set_key

    if not overrides:
        return document
    base = {k: v for k, v in document.items() if k != "sweep"}
    problems = []
    for name in overrides:
        problems += _name_problems(name, f"{source}: --set {name}", base)
    if problems:
        raise ScenarioError(problems)
    out = copy.deepcopy(document)
    for name, value in overrides.items():
        set_key(out, name, value)
    return out


def read(path: str | Path, overrides: Mapping[str, Any] | None = None) -> tuple[Path, dict]:
    """:func:`pycontrol.experiment.scenario.read_toml` with ``overrides`` applied."""
    file, document = read_toml(path)
    return file, apply(document, overrides, source=str(file))


def load(path: str | Path, *, fmu: Any = None, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """:func:`pycontrol.experiment.scenario.load` with ``overrides`` applied before
    validation."""
    file, document = read(path, overrides)
    scenario = parse(document, source=str(file), base_dir=file.parent, fmu=fmu)
    if scenario.name is None:
        scenario = scenario.model_copy(update={"name": file.stem})
    return scenario


def load_sweep(path: str | Path, *, fmu: Any = None, overrides: Mapping[str, Any] | None = None) -> Any:
    """:func:`pycontrol.experiment.sweep_spec.load_sweep` with ``overrides`` applied to its
    scenario keys (the points' common base) before its points are generated."""
    from pycontrol.experiment.sweep_spec import parse_sweep

    file, document = read(path, overrides)
    return parse_sweep(document, source=str(file), base_dir=file.parent, fmu=fmu, name=file.stem)
