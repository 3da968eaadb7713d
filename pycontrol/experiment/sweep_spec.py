"""Sweep files: a scenario file plus a ``[sweep]`` table that varies some of its keys.

Each swept parameter is a scenario key by its dotted name (``plant.D1``,
``nominal.parameters.mu1``, ``timing.period``, ``path.radius``, ``path.centre`` or one
coordinate ``path.centre[0]``, ``training.period``, ...). The points of a sweep are the
product of its axes: every ``[sweep.grid]`` parameter is an axis (a list of values, or
generated levels), and a ``[sweep.sample]`` (seeded uniform random or Latin-hypercube
points, :mod:`scipy.stats.qmc`) is one more axis whose values are points in the box of its
ranges. ``[sweep.together]`` makes a parameter take another's value at every point
(``"plant.D2" = "plant.D1"``).

Validation reports every problem at once, naming the file and the key: first the
``[sweep]`` table itself (pydantic, like :mod:`pycontrol.experiment.scenario`), then every
generated point through the scenario schema and its model checks, naming the point and
its values; a problem every point shares is reported once, with the points it concerns.
:func:`schema_markdown` renders the keys for the README (a test keeps the two in sync).
"""

from __future__ import annotations

import copy
import itertools
import math
import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import Discriminator, Field, Tag, ValidationError, model_validator

from pycontrol.cache import digest
from pycontrol.experiment.scenario import (Scenario, ScenarioError, _Table, parse, problems_from, read_toml,
                                           tables_markdown)

#: Most points one sweep may have (a typo in a count should not start a million runs).
MAX_POINTS = 100_000
#: Generated levels and samples are rounded to this many significant digits, so that
#: ``0.08`` from a log grid is 0.08 and not 0.08000000000000002 (and reads so in files).
SIGNIFICANT_DIGITS = 12

Value = Union[float, str, bool, list[float]]
_NAME = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\.[A-Za-z_][A-Za-z0-9_]*)*)(?:\[(\d+)\])?$")


class Levels(_Table):
    """Levels generated between two values (both included)."""

    low: float = Field(description="first level")
    high: float = Field(description="last level")
    count: Annotated[int, Field(ge=2, le=10_000)] = Field(description="number of levels")
    scale: Literal["linear", "log"] = Field("linear", description="evenly spaced values, or logarithms")

    @model_validator(mode="after")
    def _ordered(self):
        _check_interval(self.low, self.high, self.scale)
        return self

    def values(self) -> list[float]:
        space = np.geomspace if self.scale == "log" else np.linspace
        return [_rounded(v) for v in space(self.low, self.high, self.count)]


class Interval(_Table):
    """A range a sampled parameter is drawn from."""

    low: float = Field(description="lower bound")
    high: float = Field(description="upper bound")
    scale: Literal["linear", "log"] = Field("linear", description="uniform in the value, or in its logarithm")

    @model_validator(mode="after")
    def _ordered(self):
        _check_interval(self.low, self.high, self.scale)
        return self

    def map(self, unit: np.ndarray) -> list[float]:
        """Points of the unit interval (n,) mapped into this range."""
        if self.scale == "log":
            lo, hi = math.log(self.low), math.log(self.high)
            return [_rounded(math.exp(lo + u * (hi - lo))) for u in unit]
        return [_rounded(self.low + u * (self.high - self.low)) for u in unit]


def _check_interval(low: float, high: float, scale: str) -> None:
    if not low < high:
        raise ValueError(f"low = {low!r} must be below high = {high!r}")
    if scale == "log" and low <= 0:
        raise ValueError(f"scale = 'log' needs low > 0, got {low!r}")


def _rounded(value: float) -> float:
    return float(f"{float(value):.{SIGNIFICANT_DIGITS}g}")


def _axis_tag(value) -> str:
    return "levels" if isinstance(value, dict) else "values"


Axis = Annotated[Union[Annotated[Annotated[list[Value], Field(min_length=1)], Tag("values")],
                       Annotated[Levels, Tag("levels")]], Discriminator(_axis_tag)]


class Sample(_Table):
    """Seeded points in the box of the ``ranges`` (one axis of the sweep)."""

    method: Literal["random", "latin_hypercube"] = Field(
        description="uniform random points, or a Latin hypercube (scipy.stats.qmc)")
    count: Annotated[int, Field(ge=1, le=MAX_POINTS)] = Field(description="number of points")
    seed: Annotated[int, Field(ge=0)] = Field(0, description="random seed: the same seed gives the same points")
    ranges: Annotated[dict[str, Interval], Field(min_length=1)] = Field(
        description="parameter (dotted name) -> {low, high, scale}")

    def values(self) -> list[dict[str, float]]:
        """The sampled points, each as parameter -> value."""
        from scipy.stats import qmc

        names = list(self.ranges)
        if self.method == "latin_hypercube":
            unit = qmc.LatinHypercube(d=len(names), rng=np.random.default_rng(self.seed)).random(self.count)
        else:
            unit = np.random.default_rng(self.seed).random((self.count, len(names)))
        columns = {name: self.ranges[name].map(unit[:, j]) for j, name in enumerate(names)}
        return [{name: columns[name][i] for name in names} for i in range(self.count)]


class Sweep(_Table):
    """The ``[sweep]`` table."""

    description: str = Field("", description="what this sweep asks")
    grid: dict[str, Axis] = Field(
        default_factory=dict, description="parameter (dotted name) -> its values: a list, or levels "
                                          "{low, high, count, scale}; the points are the product of the axes")
    together: dict[str, str] = Field(
        default_factory=dict, description="parameter -> the swept parameter whose value it takes at every point "
                                          "(\"plant.D2\" = \"plant.D1\")")
    sample: Sample | None = Field(None, description="seeded random or Latin-hypercube points: one more axis")
    point_files: Literal["all", "summary"] = Field(
        "all", description="what each point writes in DIR/points/<point>/: all the scenario's outputs (summary, "
                           "CSVs, plots), or summary.json alone (large sweeps of cheap points)")


_TAGS = {"values": None, "levels": Levels}


@dataclass(frozen=True)
class SweepPoint:
    """One point of a sweep.

    Attributes
    ----------
    name : ``p000``, ``p001``, ... in the order of the product of the axes.
    values : parameter (dotted name) -> its value here (the followers included).
    document : the point's scenario document (the sweep file less ``[sweep]``, with the values set).
    scenario : the validated scenario.
    """

    name: str
    values: dict
    document: dict
    scenario: Scenario

    @cached_property
    def key(self) -> str:
        """SHA-256 of the point's scenario document (what its results depend on, with the FMU)."""
        return digest(self.document)

    def label(self) -> str:
        """``p003 (plant.D1 = 8.0, ...)`` for messages."""
        return f"{self.name} (" + ", ".join(f"{k} = {v!r}" for k, v in self.values.items()) + ")"


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep file.

    Attributes
    ----------
    name : the sweep's name (the scenario's ``name``, default the file name).
    source : the file it came from (for messages).
    base_dir : folder of the sweep file (resolves the files its scenario names).
    sweep : the ``[sweep]`` table.
    axes : the independent parameters, grid first, then sampled (what plots are drawn against).
    parameters : every parameter that varies: the axes, then the followers (the CSV's columns).
    points : the points, in order.
    """

    name: str
    source: str
    base_dir: Path
    sweep: Sweep
    axes: tuple[str, ...]
    parameters: tuple[str, ...]
    points: tuple[SweepPoint, ...]

    @property
    def grid_shape(self) -> tuple[int, ...] | None:
        """Levels per grid axis when the sweep is a grid alone (None with a sample)."""
        if self.sweep.sample is not None:
            return None
        return tuple(len(_axis_values(axis)) for axis in self.sweep.grid.values())


def _axis_values(axis) -> list:
    return axis.values() if isinstance(axis, Levels) else list(axis)


def _name_problems(name: str, where: str, base: dict) -> list[str]:
    """Problems of a dotted parameter name against the base document."""
    match = _NAME.match(name)
    if match is None:
        return [f"{where}: {name!r} is not a dotted key name (like plant.D1 or path.centre[0])"]
    head, rest, index = match.group(1), match.group(2), match.group(3)
    if head not in Scenario.model_fields or head == "name":
        return [f"{where}: {head!r} is not a scenario table or key that a sweep can vary; "
                f"known: {', '.join(k for k in Scenario.model_fields if k != 'name')}"]
    value, walked = base, []
    for part in [head, *filter(None, rest.split("."))]:
        if not isinstance(value, dict):
            return [f"{where}: {'.'.join(walked)} is not a table in the sweep file"]
        walked.append(part)
        value = value.get(part, {})
    if index is not None and not (isinstance(value, list) and int(index) < len(value)):
        return [f"{where}: {'.'.join(walked)} has no element {index} in the sweep file "
                f"(give the whole list in the file)"]
    return []


def set_key(document: dict, name: str, value) -> None:
    """Set the key ``name`` (dotted, optionally ending ``[i]``) of ``document`` in place,
    making the tables on the way; the name has been checked by :func:`_name_problems`."""
    match = _NAME.match(name)
    parts = [match.group(1), *filter(None, match.group(2).split("."))]
    table = document
    for part in parts[:-1]:
        table = table.setdefault(part, {})
    if match.group(3) is None:
        table[parts[-1]] = copy.deepcopy(value)
    else:
        table[parts[-1]][int(match.group(3))] = value


def _sweep_problems(sweep: Sweep, source: str, base: dict) -> list[str]:
    """Checks across the keys of ``[sweep]``."""
    out = []
    grid, sampled = list(sweep.grid), list(sweep.sample.ranges) if sweep.sample else []
    for name in grid:
        out += _name_problems(name, f"{source}: sweep.grid.\"{name}\"", base)
        values = _axis_values(sweep.grid[name])
        repeated = sorted({repr(v) for v in values if values.count(v) > 1})
        if repeated:
            out.append(f"{source}: sweep.grid.\"{name}\": repeated values {', '.join(repeated)}")
    for name in sampled:
        out += _name_problems(name, f"{source}: sweep.sample.ranges.\"{name}\"", base)
        if name in sweep.grid:
            out.append(f"{source}: sweep.sample.ranges.\"{name}\": also in sweep.grid; vary it in one place")
    swept = set(grid) | set(sampled)
    for follower, leader in sweep.together.items():
        where = f"{source}: sweep.together.\"{follower}\""
        out += _name_problems(follower, where, base)
        if follower in swept:
            out.append(f"{where}: it is swept itself; a parameter follows another or is swept, not both")
        if leader not in swept:
            hint = f" ({leader!r} follows {sweep.together[leader]!r}: name that one)" \
                if leader in sweep.together else ""
            out.append(f"{where} = {leader!r}: not a swept parameter{hint}; swept: {', '.join(sorted(swept)) or 'none'}")
    if not swept:
        out.append(f"{source}: sweep: nothing to sweep: give sweep.grid or sweep.sample")
    count = math.prod(len(_axis_values(a)) for a in sweep.grid.values()) * (sweep.sample.count if sweep.sample else 1)
    if count > MAX_POINTS:
        out.append(f"{source}: sweep: {count} points, more than {MAX_POINTS}")
    return out


def _generate(sweep: Sweep) -> list[dict]:
    """Every point's values (parameter -> value, followers last), in order."""
    axes = [[{name: v} for v in _axis_values(axis)] for name, axis in sweep.grid.items()]
    if sweep.sample is not None:
        axes.append(sweep.sample.values())
    points = []
    for combination in itertools.product(*axes):
        values = {k: v for part in combination for k, v in part.items()}
        values.update({follower: values[leader] for follower, leader in sweep.together.items()})
        points.append(values)
    return points


def _grouped(problems: dict[str, list[str]], labels: dict[str, str], source: str, total: int) -> list[str]:
    """Point problems as lines; one shared by several points is one line naming them."""
    out = []
    for text, names in problems.items():
        if len(names) == 1:
            where = f"point {labels[names[0]]}"
        else:
            shown = ", ".join(names) if len(names) <= 6 else f"{', '.join(names[:3])}, ..., {names[-1]}"
            where = f"points {shown} ({len(names)} of {total})"
        out.append(f"{source}, {where}: {text}")
    return out


def parse_sweep(document: dict, *, source: str = "<sweep>", base_dir: str | Path = ".", fmu=None,
                name: str | None = None) -> SweepSpec:
    """Validate a sweep document (a parsed TOML table) and generate its points; raises
    :class:`~pycontrol.experiment.scenario.ScenarioError` listing every problem.

    Parameters
    ----------
    document : the parsed TOML: scenario keys and a ``[sweep]`` table.
    source : the file name used in messages.
    base_dir : resolves the files the scenario names.
    fmu : the plant FMU the points are checked against (see
        :func:`pycontrol.experiment.scenario.parse`).
    name : the sweep's name when the document has none (default ``"sweep"``).
    """
    if not isinstance(document, dict):
        raise ScenarioError([f"{source}: expected a table of keys, got {type(document).__name__}"])
    base = {k: v for k, v in document.items() if k != "sweep"}
    if "sweep" not in document:
        raise ScenarioError([f"{source}: sweep: missing: a sweep file is a scenario file with a [sweep] table"])
    try:
        sweep = Sweep.model_validate(document["sweep"])
    except ValidationError as exc:
        raise ScenarioError(problems_from(exc, source, root=Sweep, prefix=("sweep",), tags=_TAGS)) from None
    problems = _sweep_problems(sweep, source, base)
    if problems:
        raise ScenarioError(problems)
    sweep_name = base.get("name") if isinstance(base.get("name"), str) else (name or "sweep")
    all_values = _generate(sweep)
    width = max(3, len(str(len(all_values) - 1)))
    points, failures, labels = [], {}, {}
    for index, values in enumerate(all_values):
        point_name = f"p{index:0{width}d}"
        point_doc = copy.deepcopy(base)
        for key, value in values.items():
            set_key(point_doc, key, value)
        point_doc["name"] = f"{sweep_name} {point_name}"
        label = f"{point_name} (" + ", ".join(f"{k} = {v!r}" for k, v in values.items()) + ")"
        labels[point_name] = label
        try:
            scenario = parse(point_doc, source="\0", base_dir=base_dir, fmu=fmu)
        except ScenarioError as exc:
            for problem in exc.problems:
                failures.setdefault(problem.removeprefix("\0: ").replace("\0", source), []).append(point_name)
            continue
        points.append(SweepPoint(point_name, values, point_doc, scenario))
    if failures:
        raise ScenarioError(_grouped(failures, labels, source, len(all_values)))
    axes = tuple(sweep.grid) + tuple(sweep.sample.ranges if sweep.sample else ())
    return SweepSpec(name=sweep_name, source=source, base_dir=Path(base_dir), sweep=sweep, axes=axes,
                     parameters=axes + tuple(sweep.together), points=tuple(points))


def load_sweep(path: str | Path, *, fmu=None) -> SweepSpec:
    """Read and validate a sweep file (a path, or a shipped scenario's name); raises
    :class:`~pycontrol.experiment.scenario.ScenarioError` listing every problem."""
    path, document = read_toml(path)
    return parse_sweep(document, source=str(path), base_dir=path.parent, fmu=fmu, name=path.stem)


def schema_markdown() -> str:
    """The keys of the ``[sweep]`` table as Markdown tables (for the README)."""
    return tables_markdown([("[sweep]", Sweep), ("sweep.grid levels", Levels), ("[sweep.sample]", Sample),
                            ("sweep.sample.ranges", Interval)])
