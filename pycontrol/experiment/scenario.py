"""Scenario files: one TOML file describes one experiment, in SI units.

Loading validates everything and reports every problem at once, each with the file, the
key, the value and what was expected (:class:`ScenarioError`). The schema is written
with pydantic (types, ranges, unknown keys, one path kind per table); checks that need
the model (parameter names and ranges of the plant FMU, reachable workspace) run after.
Every key is documented in the README (generated from this schema by
:func:`schema_markdown`; a test keeps the two in sync).
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
from pathlib import Path
from typing import Annotated, Literal, Union, get_args, get_origin

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model, field_validator, model_validator

from pycontrol.errors import ContourError, did_you_mean
from pycontrol.experiment.registry import PAPER, REGISTRY

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
#: (x, y) [m]. TOML arrays are lists, so fixed-size lists rather than tuples (strict mode).
Point = Annotated[list[float], Field(min_length=2, max_length=2)]
Pair = Annotated[list[Positive], Field(min_length=2, max_length=2)]


class ScenarioError(ContourError):
    """A scenario file is invalid; ``problems`` lists each one as a line
    ``file: key = value: expected ...``."""

    def __init__(self, problems: list[str]):
        self.problems = problems
        super().__init__("\n".join(problems))


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


class CornerRule(_Table):
    """How polyline corners are rounded by tangent arcs (paper eq. 8, section III.2.1).
    Give ``eps_max`` (rule 2), or ``a_c_max`` with ``v_t_min`` (rule 1)."""

    eps_max: Positive | None = Field(None, description="largest corner error allowed [m] (rule 2)")
    v_t_min: Positive | None = Field(None, description="lowest tangential speed on corner arcs [m/s] (rule 1)")

    @model_validator(mode="after")
    def _one_rule(self):
        if (self.eps_max is None) == (self.v_t_min is None):
            raise ValueError("give exactly one of eps_max (rule 2) or v_t_min (rule 1, with limits.a_c_max)")
        return self


class CirclePath(_Table):
    """A circle (paper eq. 20)."""

    kind: Literal["circle"] = Field(description="path kind")
    centre: Point = Field(description="centre (x, y) [m]")
    radius: Positive = Field(description="radius [m]")
    direction: Literal["ccw", "cw"] = Field("ccw", description="direction of travel")
    start_angle: float = Field(0.0, description="angle of the start point from the +x axis [rad]")


class TrainingCurvePath(_Table):
    """The paper's training curve (eq. 19, garbled in print): a circle of radius R with a
    harmonic of amplitude R/5; the harmonic's order is a parameter."""

    kind: Literal["training_curve"] = Field(description="path kind")
    centre: Point = Field(description="centre (x, y) [m]")
    radius: Positive = Field(description="radius R of the base circle [m]")
    harmonic: Annotated[int, Field(ge=2, le=20)] = Field(
        3, description="order n of the harmonic term R/5 cos(n theta)")


class PolylinePath(_Table):
    """Straight segments between points, every corner rounded by a tangent arc."""

    kind: Literal["polyline"] = Field(description="path kind")
    points: Annotated[list[Point], Field(min_length=2)] = Field(description="corner points, a list of (x, y) [m]")
    corner: CornerRule = Field(description="corner rounding rule")
    closed: bool = Field(False, description="back to the first point at the end (it is added to points; the "
                                            "motion starts and stops there, so that point is not rounded)")

    @model_validator(mode="before")
    @classmethod
    def _close(cls, table):
        """With ``closed = true``, the first point appended unless the last one is it."""
        if isinstance(table, dict) and table.get("closed") is True and isinstance(table.get("points"), list) \
                and len(table["points"]) >= 2 and table["points"][-1] != table["points"][0]:
            table = {**table, "points": [*table["points"], table["points"][0]]}
        return table


class CsvPath(_Table):
    """A polyline read from a CSV file of points (two columns x, y [m], optional header),
    path relative to the scenario file; corners rounded as for ``polyline``."""

    kind: Literal["csv"] = Field(description="path kind")
    file: str = Field(description="CSV file with x, y columns [m], relative to the scenario file")
    corner: CornerRule = Field(description="corner rounding rule")


PathSpec = Annotated[Union[CirclePath, TrainingCurvePath, PolylinePath, CsvPath], Field(discriminator="kind")]


class Timing(_Table):
    """The time law along the path."""

    law: Literal["fixed_period", "paper", "optimal", "raw"] = Field(
        description="fixed_period: constant speed, one lap in `period` (closed paths); paper: the paper's "
                    "corner arcs + maximum joint acceleration strategy; optimal: minimum time (CasADi); "
                    "raw: sharp corners at the assigned speed v_s")
    period: Positive | None = Field(None, description="lap time for fixed_period [s]")


class Limits(_Table):
    """Limits of the arm: the realizable trajectory honours them (paper eqs. 1, 2, 9), and
    ``tau_max`` is also the actual plant's torque saturation unless ``[plant]`` sets
    ``tau_max1``/``tau_max2``."""

    tau_max: Pair = Field([2.0, 1.0], description="motor torque limits [N.m]")
    v_s: Positive = Field(0.2, description="assigned Cartesian speed of the end effector [m/s]")
    a_c_max: Positive | None = Field(None, description="maximum Cartesian acceleration on corner arcs, "
                                                       "paper law and corner rule 1 [m/s2]")
    acceleration: Positive | None = Field(None, description="bound on the tool's Cartesian acceleration, "
                                                            "optimal law [m/s2]")
    torque_rate: Positive | None = Field(None, description="bound on the rate of torque change, optimal law [N.m/s]")
    torque_margin: Annotated[float, Field(ge=0.0, lt=0.9)] = Field(
        0.0, description="the paper and optimal laws plan to (1 - torque_margin) x tau_max with the nominal "
                         "model, leaving the rest for what the model lacks (a plant with more friction or "
                         "inertia saturates at the whole limit); the plant still saturates at tau_max")
    hold_aware: bool = Field(True, description="plan for the command hold (simulation.hold): the torque "
                                               "ripple within each hold stays inside tau_max")
    saturation: Literal["error", "warn"] = Field(
        "error", description="a fixed_period or raw trajectory whose torque, forecast by `pycontrol validate` "
                             "with the nominal model, exceeds the plant's limits: refuse the scenario (error), or "
                             "warn and run it")


class Simulation(_Table):
    """How the plant FMU is run."""

    hold: Positive = Field(1e-3, description="command period: each command is held this long [s]")
    hold_rule: Literal["average", "midpoint", "start"] = Field(
        "average", description="how a controller's continuous command becomes the held one: its mean "
                               "over the hold, its value at mid-hold, or at the hold's start (naive)")
    interface: Literal["CoSimulation", "ModelExchange"] = Field("CoSimulation", description="FMU interface")


class Controllers(_Table):
    """Which feedforward controllers to compare (the registry,
    :mod:`pycontrol.experiment.registry`), and saved networks to use instead of training."""

    compare: Annotated[list[Literal[tuple(REGISTRY)]], Field(min_length=1)] = Field(
        list(PAPER), description="any of " + ", ".join(REGISTRY) + " (default: the paper's, "
                                 + ", ".join(PAPER) + "; without a [training] table those that need none, "
                                 + ", ".join(k for k in PAPER if not REGISTRY[k].learned) + ")")
    networks: dict[str, str] = Field(
        default_factory=dict, description="saved network files (JSON, as `pycontrol train` writes them) "
                                          "to use instead of training, by controller, relative to the "
                                          "scenario file; refused when trained for another nominal model")
    ilc_trials: Annotated[int, Field(ge=1, le=50)] = Field(
        5, description="ilc: trials of iterative learning control on the test motion")
    out_of_range: Literal["error", "warn"] = Field(
        "error", description="a test motion beyond a paper network's input range (Z_max), found before "
                             "training: refuse the scenario (error), or warn and run it (that controller fails "
                             "alone)")

    @model_validator(mode="after")
    def _networks_for_learned_controllers(self):
        wrong = [k for k in self.networks if k not in self.compare or not REGISTRY[k].network
                 or not REGISTRY[k].network.trained]
        if wrong:
            raise ValueError(f"networks given for {wrong}: only for trained controllers in compare "
                             f"({[k for k in self.compare if REGISTRY[k].learned and REGISTRY[k].network.trained]})")
        return self


class TrainingMotion(_Table):
    """One training motion: a path with its time law, or the scenario's own test motion
    (re-teaching on the job, as a user re-teaches a robot on its task)."""

    path: PathSpec | None = Field(None, description="the motion's path (a path table as [path])")
    law: Literal["fixed_period", "paper", "optimal"] = Field(
        "fixed_period", description="its time law: fixed_period (closed paths, one lap in `period`), or paper / "
                                    "optimal under the scenario's [limits] (polylines)")
    period: Positive | None = Field(None, description="lap time [s] for fixed_period (default: training.period)")
    v_s: Positive | None = Field(None, description="assigned tool speed [m/s] for paper / optimal (default: "
                                                   "limits.v_s)")
    test_motion: bool = Field(False, description="true: this motion is the scenario's test motion itself "
                                                 "(path and timing as [path] and [timing]; give no path)")

    @model_validator(mode="after")
    def _path_or_test(self):
        if self.test_motion == (self.path is not None):
            raise ValueError("give exactly one of path or test_motion = true")
        return self


class TrainingDesign(_Table):
    """Training motions designed for identification (:mod:`pycontrol.learning.excitation`):
    circles in a workspace region maximizing the identification's information, under the
    scenario's ``limits.tau_max`` and ``limits.v_s``; designed once, cached by content."""

    region: Annotated[list[float], Field(min_length=3, max_length=3)] = Field(
        description="(x, y, size) [m]: the square region of side size around (x, y)")
    motions: Annotated[int, Field(ge=1, le=12)] = Field(4, description="number of circles")
    seed: Annotated[int, Field(ge=0)] = Field(0, description="seed of the design's random starts")
    reach_beyond: Annotated[float, Field(ge=0, le=0.2)] = Field(
        0.03, description="how far the circles may leave the region [m]")

    @field_validator("region")
    @classmethod
    def _positive_size(cls, value: list[float]):
        if not value[2] > 0:
            raise ValueError(f"size {value[2]!r} must be > 0 [m]")
        return value


class Training(_Table):
    """How the networks are trained (used when a learned controller is compared): on the
    plant, along ``path`` and/or every entry of ``motions``. ``plan`` names a TOML file
    whose ``[training]`` table holds these keys (a plan shared by scenarios); the
    scenario's own keys override the plan's."""

    plan: str | None = Field(None, description="a training plan file (TOML with a [training] table), relative to "
                                               "the scenario file; the keys here override it")
    design: TrainingDesign | None = Field(None, description="training motions designed for identification "
                                                            "(instead of a plan; driven with path and motions, if given)")
    path: PathSpec | None = Field(None, description="training path (a path table as [path]; the paper: the "
                                                    "training curve), timed by the fixed-period law")
    period: Positive = Field(10.0, description="lap time of the training path [s] (fixed-period law)")
    motions: list[TrainingMotion] = Field(default_factory=list,
                                          description="further training motions (several centres, radii, speeds, "
                                                      "corner paths, the test motion): all are driven every round")
    method: Literal["lm", "backprop"] = Field("lm", description="the paper's networks: batch Levenberg-Marquardt "
                                                                "or the paper's backprop")
    rounds: Annotated[int, Field(ge=1, le=10)] = Field(1, description="collect/refit rounds")
    z_max_ratio: Positive = Field(20.0, description="Z_max of the appendix initialization / the training "
                                                    "range of each network input")
    seed: Annotated[int, Field(ge=0)] = Field(0, description="random seed (pattern order of backprop)")
    units: Annotated[int, Field(ge=2, le=200)] = Field(
        40, description="gated residual network (gnn): units per input and joint")

    log: str | list[str] | None = Field(
        None, description="a CSV log of the arm (docs/logs.md), or a list of logs of one arm, relative to the "
                          "scenario file: their samples are the teaching patterns (one round; no training motion "
                          "is driven), one parameter set identified from all of them (the last log held out for "
                          "the decisions; one log: its last quarter)")
    log_columns: dict[str, str] = Field(default_factory=dict, description="with logs: role -> header of the "
                                        "logs' columns (roles t u1 u2 q1 q2 qd1 qd2 qdd1 qdd2 tau1 tau2)")
    log_units: dict[str, str] = Field(default_factory=dict, description="with logs: quantity -> unit (t: s|ms, "
                                      "u, q: rad|deg, qd: rad/s|deg/s, qdd: rad/s2|deg/s2, tau: N.m|mN.m)")
    identification: Literal["output_error", "equation_error"] = Field(
        "output_error", description="with logs: output error (the model simulated under the logged commands, "
                                    "fitted to the measured angles) or equation error (the command fitted on "
                                    "filtered, differentiated angles). Teaching data driven on the plant FMU carry "
                                    "its exact accelerations: they are identified by equation error")

    @property
    def logs(self) -> list[str]:
        """The training logs (none, one or several), as the scenario names them."""
        return [] if self.log is None else [self.log] if isinstance(self.log, str) else list(self.log)

    @model_validator(mode="after")
    def _some_motion(self):
        if self.log is not None and not self.logs:
            raise ValueError("log = []: name at least one log")
        if (self.log_columns or self.log_units) and self.log is None:
            raise ValueError("log_columns and log_units describe logs: give training.log too")
        if self.log is not None:
            from pycontrol.learning.logs import DEFAULT_COLUMNS, UNITS, unit_quantities

            for role in self.log_columns:
                if role not in DEFAULT_COLUMNS:
                    raise ValueError(f"log_columns: unknown role {role!r}{did_you_mean(role, DEFAULT_COLUMNS)}; "
                                     f"roles: {', '.join(DEFAULT_COLUMNS)}")
            quantities = unit_quantities()
            for quantity, unit in self.log_units.items():
                if quantity not in quantities:
                    raise ValueError(f"log_units: unknown quantity {quantity!r}{did_you_mean(quantity, quantities)}; "
                                     f"known: {', '.join(quantities)}")
                if unit not in UNITS[quantities[quantity]]:
                    raise ValueError(f"log_units.{quantity} = {unit!r}: known units "
                                     f"{', '.join(UNITS[quantities[quantity]])}")
            if self.path is not None or self.motions or self.design is not None:
                raise ValueError("give either a log or training motions (path, motions, design), not both")
            if self.rounds != 1:
                raise ValueError(f"rounds = {self.rounds}: a log is one round of teaching patterns")
        elif self.path is None and not self.motions and self.design is None:
            raise ValueError("give a training path, or motions, or a design, or several, or a log")
        if self.design is not None and self.plan is not None:
            raise ValueError("give design or plan, not both: a design makes the training plan")
        return self


#: The ``modelica`` key of ``[plant]`` and ``[nominal]``.
_MODELICA_DOC = ("folder of the Modelica package (holding package.mo), relative to the scenario file; "
                 "its top model is ServoArm (default: the shipped ContourArm)")


class Plant(_Table):
    """The actual arm: the Modelica package its FMU is built from, and overrides of any of
    that package's parameters (names, units and bounds as its declarations: Kp1 ...
    mu_s2, v_st, v_fric, q1_0 ..., and whatever the package adds). With ``--fmu``, the
    parameters are the given FMU's and ``modelica`` must be left out."""

    model_config = ConfigDict(extra="allow", strict=True, allow_inf_nan=False, frozen=True)
    __pydantic_extra__: dict[str, Annotated[float, Field(allow_inf_nan=False)]]

    modelica: str | None = Field(None, description=_MODELICA_DOC)

    @property
    def parameters(self) -> dict[str, float]:
        """Parameter name -> value [SI units], as the file gives them."""
        return dict(self.__pydantic_extra__ or {})


class Nominal(_Table):
    """The controller's model of the arm: the Modelica package it is derived from, a base,
    and overrides of any of that package's parameters (names, units and bounds as its
    declarations: Kp1 ... mu_s2, v_st; the Coulomb regularization is ``sign_smoothing``,
    not ``v_fric``)."""

    modelica: str | None = Field(None, description=_MODELICA_DOC)
    base: Literal["plant", "paper"] = Field("plant", description="start from the actual plant's values or the paper's")
    parameters: dict[str, float] = Field(default_factory=dict, description="overrides, SI units")
    sign_smoothing: Literal["plant"] | Annotated[float, Field(ge=0, allow_inf_nan=False)] = Field(
        "plant", description="Coulomb sgn of the model: 'plant' (tanh with the plant's v_fric), "
                             "0 (the paper's exact sgn) or a velocity [rad/s]")


class Scenario(_Table):
    """One experiment."""

    name: str | None = Field(None, description="name used for the output folder (default: file name)")
    description: str = Field("", description="what this scenario is and where it comes from")
    path: PathSpec = Field(description="the objective contour")
    timing: Timing = Field(default_factory=lambda: Timing(law="optimal"),
                           description="time law (default: law = 'optimal', minimum time under [limits])")
    limits: Limits = Field(default_factory=Limits, description="torque and speed limits")
    plant: Plant = Field(default_factory=Plant, description="the actual arm: its Modelica package and parameter "
                                                            "overrides, SI units")
    nominal: Nominal = Field(default_factory=Nominal, description="the controller's model of the arm")
    simulation: Simulation = Field(default_factory=Simulation, description="plant simulation settings")
    controllers: Controllers = Field(default_factory=Controllers, description="controllers to compare")
    training: Training | None = Field(None, description="network training; required for gnn_* controllers")

    @model_validator(mode="before")
    @classmethod
    def _untrained_comparison_without_training(cls, document):
        """Without a ``[training]`` table and an explicit ``controllers.compare``, the
        default comparison is the paper's controllers that need no training."""
        if isinstance(document, dict) and document.get("training") is None:
            controllers = document.get("controllers", {})
            if isinstance(controllers, dict) and "compare" not in controllers:
                untrained = [k for k in PAPER if not REGISTRY[k].learned]
                document = {**document, "controllers": {**controllers, "compare": untrained}}
        return document


#: Other tools' words for a value of ours, offered as "did you mean" when they are not close
#: in spelling (the time laws: toppra and the literature say minimum time).
SYNONYMS = {"minimum_time": "optimal", "min_time": "optimal", "time_optimal": "optimal", "minimum-time": "optimal",
            "constant_speed": "fixed_period", "constant_velocity": "fixed_period", "fixed": "fixed_period",
            "periodic": "fixed_period"}

#: Discriminated-union tags pydantic puts in error locations, and the table each stands for.
PATH_TAGS = {"circle": CirclePath, "training_curve": TrainingCurvePath, "polyline": PolylinePath, "csv": CsvPath}


def _key(loc: tuple, tags=PATH_TAGS) -> str:
    """A TOML key path of an error location: tags left out, dotted names quoted."""
    parts = []
    for item in loc:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        elif item in tags:
            continue  # discriminated-union tag, not a key
        else:
            text = f'"{item}"' if "." in str(item) else str(item)
            parts.append(("." if parts else "") + text)
    return "".join(parts) or "(top level)"


def _tables_in(annotation) -> list[type[BaseModel]]:
    """The tables (pydantic models) an annotation may hold (through Annotated, unions)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for a in get_args(annotation) for m in _tables_in(a)]


def _allowed_keys(loc: tuple, root: type[BaseModel] = Scenario, tags=PATH_TAGS) -> list[str]:
    """Field names of the table at ``loc`` (for 'did you mean' hints)."""
    model: type[BaseModel] | None = root
    dict_key = False  # the next item is a key of a table of tables (``dict[str, Model]``)
    for item in loc[:-1]:
        if model is None:
            return []
        if item in tags:
            model = tags[item]
        elif dict_key:
            dict_key = False
        else:
            field = model.model_fields.get(item) if isinstance(item, str) else None
            if field is None:
                return []
            annotation = field.annotation
            if get_origin(annotation) is dict:
                annotation, dict_key = get_args(annotation)[1], True
            model = next(iter(_tables_in(annotation)), None)
    return list(model.model_fields) if model is not None else []


def problems_from(exc: ValidationError, source: str, *, root: type[BaseModel] = Scenario, prefix: tuple = (),
                  tags=PATH_TAGS) -> list[str]:
    """Every error of a pydantic validation of ``root`` as a line ``source: key ...``;
    ``prefix`` is the location of ``root``'s table in the file (for tables within files)."""
    out = []
    for err in exc.errors(include_url=False):
        loc = err["loc"]
        key = _key(prefix + loc, tags)
        if err["type"] == "extra_forbidden":
            allowed = _allowed_keys(loc, root, tags)
            msg = "unknown key" + did_you_mean(str(loc[-1]), allowed)
            if allowed:
                msg += f"; allowed here: {', '.join(allowed)}"
            out.append(f"{source}: {key}: {msg}")
        elif err["type"] == "missing":
            out.append(f"{source}: {key}: missing required key")
        else:
            value = err.get("input")
            shown = repr(value) if not isinstance(value, dict) else "{...}"
            if len(shown) > 60:
                shown = shown[:57] + "..."
            msg = err["msg"].removeprefix("Value error, ")
            if err["type"] == "literal_error" and isinstance(value, str):  # a misspelt name, or another's word
                expected = re.findall(r"'([^']*)'", str(err.get("ctx", {}).get("expected", "")))
                hint = did_you_mean(value, expected)
                if not hint and SYNONYMS.get(value.lower()) in expected:
                    hint = f" (did you mean {SYNONYMS[value.lower()]!r}?)"
                msg += hint
            out.append(f"{source}: {key} = {shown}: {msg}")
    return out


#: The scenario with every table optional: what validates of a document that does not (the
#: model checks then run on the parts that are valid themselves).
_Partial = create_model("_Partial", __base__=Scenario, path=(PathSpec | None, None), timing=(Timing | None, None))


def _salvage(document: dict, exc: ValidationError, rounds: int = 8) -> tuple[BaseModel | None, list[str]]:
    """What validates of ``document`` after the schema refused it: every key an error
    points at is dropped (a list of names loses the bad name, other lists and a table's
    own errors drop the key holding them) and the rest is validated again, until it does.
    Returns the partial scenario (its refused tables None or at their defaults; None when
    nothing validates) and the dropped keys (as :func:`_key` writes them)."""
    doc, dropped = copy.deepcopy(document), []
    for _ in range(rounds):
        targets = []
        for err in exc.errors(include_url=False):
            target, node = (), doc
            for step in err["loc"]:
                if isinstance(node, dict) and step in node or isinstance(node, list) and isinstance(step, int) \
                        and 0 <= step < len(node):
                    if isinstance(node, list) and not isinstance(node[step], dict) \
                            and not all(isinstance(v, str) for v in node):
                        break  # a point's coordinate: the list's key goes, not one number
                    target, node = target + (step,), node[step]
                elif step not in PATH_TAGS:
                    break
            if not target:
                return None, dropped
            if target not in targets:
                targets.append(target)
            dropped.append(_key(err["loc"]))
        order = lambda t: (len(t), [(x, "") if isinstance(x, int) else (0, str(x)) for x in t])  # noqa: E731
        for target in sorted(targets, key=order, reverse=True):  # the deepest first, a list's last item first
            node = doc
            for step in target[:-1]:
                node = node[step]
            del node[target[-1]]
        try:
            return _Partial.model_validate(doc), dropped
        except ValidationError as again:
            exc = again
    return None, dropped


def _resolved_packages(document: dict, base_dir: Path) -> dict:
    """``document`` with ``plant.modelica`` and ``nominal.modelica`` (when strings) made
    absolute against the scenario's folder: a parsed scenario's packages do not depend on
    the working folder."""
    out = dict(document)
    for table in ("plant", "nominal"):
        value = out.get(table)
        if isinstance(value, dict) and isinstance(value.get("modelica"), str):
            out[table] = {**value, "modelica": str((base_dir / value["modelica"]).resolve())}
    return out


def _parameter_checks(scenario: Scenario, source: str, fmu) -> tuple[list[str], list[str]]:
    """``[plant]`` against the parameters of its FMU (``fmu``, when given) or of its
    package, and ``nominal.parameters`` against the controllers' package: names, bounds,
    and each package's contract. Returns the plant's problems and the nominal model's."""
    from pycontrol.experiment.tables import nominal_package, plant_package
    from pycontrol.model.dynamics import ParameterError, check_parameters
    from pycontrol.plant import parameter_info
    from pycontrol.plant.parameters import package_parameter_info

    out, parameters, known = [], None, "FMU parameter"
    if fmu is not None:
        if scenario.plant.modelica is not None:
            out.append(f"{source}: plant.modelica = {scenario.plant.modelica!r}: the plant is the FMU given ({fmu}); "
                       "give plant.modelica or an FMU, not both")
        else:
            parameters = parameter_info(fmu)
    else:
        try:
            package = plant_package(scenario)
            parameters = package_parameter_info(package)
            if not package.is_shipped:  # (the shipped package's are its default FMU's)
                known = f"parameter of {package.label()}"
        except ContourError as exc:
            out += [f"{source}: plant.modelica: {line}" if not line.startswith("plant.modelica") else f"{source}: {line}"
                    for line in str(exc).splitlines()]
    bad_plant = []
    for name, value in scenario.plant.parameters.items() if parameters is not None else ():
        info = parameters.get(name)
        if info is None:
            out.append(f"{source}: plant.{name}: unknown {known}" + did_you_mean(name, parameters)
                       + f"; known: {', '.join(parameters)}")
            bad_plant.append(name)
        elif (problem := info.problem(value)) is not None:
            out.append(f"{source}: plant.{name} = {value!r}: {problem}")
            bad_plant.append(name)
    nominal: list[str] = []
    try:
        folder = nominal_package(scenario)
        check_parameters(scenario.nominal.parameters, where=f"{source}: nominal.parameters",
                         modelica=None if folder.is_shipped else str(folder.folder))
    except ParameterError as exc:
        nominal += str(exc).splitlines()
    except ContourError as exc:
        nominal += [f"{source}: nominal.modelica: {line}" if not line.startswith("nominal.modelica")
                    else f"{source}: {line}" for line in str(exc).splitlines()]
    return out, nominal, bad_plant


def _model_checks(scenario: Scenario, source: str, base_dir: Path, fmu, refused_path=None) -> list[str]:
    """Checks that need more than the schema: parameter names and ranges (against the FMU
    ``fmu`` when given, else the plant's package), cross-key rules, reachable paths, files.
    ``refused_path``: the document's ``[path]`` when the schema refused it (a missing
    corner rule, ...): its corner points are checked for reach all the same, so that an
    unreachable point is said in the same round as the rest."""
    from pycontrol.experiment.tables import nominal_model, path_problems
    from pycontrol.model.kinematics import ArmKinematics

    out, nominal_problems, bad_plant = _parameter_checks(scenario, source, fmu)  # (``scenario`` may be partial)
    out += nominal_problems
    if scenario.timing is not None and scenario.path is not None and scenario.timing.law == "fixed_period":
        if scenario.timing.period is None:
            out.append(f"{source}: timing.period: missing: timing.law = 'fixed_period' needs a lap time [s]")
        if scenario.path.kind in ("polyline", "csv"):
            out.append(f"{source}: timing.law = 'fixed_period': only for closed paths (circle, training_curve); "
                       f"use paper, optimal or raw for path.kind = {scenario.path.kind!r}")
    kinematics = None
    try:
        # (a bad parameter of the nominal model is said once, not again by the kinematics; a
        # bad plant value the nominal model inherits was said on the plant's key: the
        # kinematics without it, so the paths are still checked)
        plant = Plant(modelica=scenario.plant.modelica,
                      **{k: v for k, v in scenario.plant.parameters.items() if k not in bad_plant})
        kept = scenario.model_copy(update={"plant": plant})
        kinematics = None if nominal_problems else ArmKinematics.of(nominal_model(kept))
    except ContourError as exc:
        out.append(f"{source}: nominal: {exc}")
    if scenario.path is None and kinematics is not None and isinstance(refused_path, dict):
        try:
            points = np.asarray(refused_path.get("points"), dtype=float).reshape(-1, 2)
            kinematics.check_reachable(points, what="point")
        except (TypeError, ValueError):
            pass  # (the points' own shape is the schema's to say)
        except ContourError as exc:
            out.append(f"{source}: path: {exc}")
    specs = [("path", scenario.path, None if scenario.timing is None else scenario.timing.law)]
    if scenario.training is not None:
        specs.append(("training.path", scenario.training.path, "fixed_period"))
        specs += [(f"training.motions[{i}].path", m.path, m.law) for i, m in enumerate(scenario.training.motions)]
    for key, spec, law in specs:
        if spec is None:
            continue
        if key != "path" and law == "fixed_period" and spec.kind in ("polyline", "csv"):
            out.append(f"{source}: {key}: the fixed-period law is for closed paths (circle, training_curve); "
                       f"give law = 'paper' or 'optimal' for path.kind = {spec.kind!r}")
            continue
        corner = getattr(spec, "corner", None)
        if corner is not None and corner.v_t_min is not None and scenario.limits.a_c_max is None:
            out.append(f"{source}: {key}.corner.v_t_min: rule 1 needs limits.a_c_max [m/s2]")
            continue
        if spec.kind == "csv" and not (base_dir / spec.file).is_file():
            out.append(f"{source}: {key}.file = {spec.file!r}: no such file ({base_dir / spec.file})")
            continue
        if kinematics is not None:
            out += path_problems(spec, key, source=source, base_dir=base_dir,
                                 a_c_max=scenario.limits.a_c_max, kinematics=kinematics)
    for log in [] if scenario.training is None else scenario.training.logs:
        if not (base_dir / log).is_file():
            out.append(f"{source}: training.log = {log!r}: no such file ({base_dir / log})")
    for name, file in scenario.controllers.networks.items():
        if not (base_dir / file).is_file():
            out.append(f"{source}: controllers.networks.{name} = {file!r}: no such file ({base_dir / file})")
    to_train = [c for c in scenario.controllers.compare
                if REGISTRY[c].learned and c not in scenario.controllers.networks]
    if to_train and scenario.training is None:
        out.append(f"{source}: training: missing: controllers.compare has {to_train}, which need a [training] "
                   "table (or saved networks in controllers.networks)")
    return out


def _with_plan(document: dict, source: str, base_dir: Path) -> dict:
    """``document`` with its ``training.plan`` file's ``[training]`` keys under its own."""
    training = document.get("training")
    if not isinstance(training, dict) or not isinstance(training.get("plan"), str):
        return document
    file = base_dir / training["plan"]
    where = f"{source}: training.plan = {training['plan']!r}"
    try:
        plan = tomllib.loads(file.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ScenarioError([f"{where}: cannot read {file}: {exc.strerror or exc}"]) from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ScenarioError([f"{where}: {file} is not a TOML file: {exc}"]) from None
    if set(plan) != {"training"} or not isinstance(plan["training"], dict) or "plan" in plan["training"]:
        raise ScenarioError([f"{where}: {file} must hold one [training] table (without a plan key of its own)"])
    return {**document, "training": {**plan["training"], **training}}


def parse(document: dict, *, source: str = "<scenario>", base_dir: str | Path = ".", fmu=None) -> Scenario:
    """Validate a scenario document (a parsed TOML table); raises :class:`ScenarioError`
    listing every problem.

    Parameters
    ----------
    document : the parsed TOML.
    source : the file name used in messages.
    base_dir : resolves relative file names (CSV paths, network files).
    fmu : the plant FMU the scenario will run on (an open :class:`pycontrol.plant.Fmu`, a
        path), or None for the FMU of ``plant.modelica``'s package: ``[plant]`` is checked
        against the parameters it declares (names, ``min``, ``max``, ``(> 0)``).
    """
    if not isinstance(document, dict):
        raise ScenarioError([f"{source}: expected a table of keys, got {type(document).__name__}"])
    if "sweep" in document:
        raise ScenarioError([f"{source}: sweep: a sweep file (it has a [sweep] table): run it with `pycontrol sweep`"])
    document = _resolved_packages(_with_plan(document, source, Path(base_dir)), Path(base_dir))
    try:
        scenario = Scenario.model_validate(document)
    except ValidationError as exc:  # the schema's problems, and the model checks of what is valid
        problems = problems_from(exc, source)
        partial, dropped = _salvage(document, exc)
        if partial is not None:
            checked = _model_checks(partial, source, Path(base_dir), fmu, refused_path=document.get("path"))
            heads = tuple(f"{source}: {key}{end}" for key in dropped for end in " :.[=")
            problems += [p for p in checked if not p.startswith(heads) and p not in problems]
        raise ScenarioError(problems) from None
    problems = _model_checks(scenario, source, Path(base_dir), fmu)
    if problems:
        raise ScenarioError(problems)
    return scenario


def read_toml(path: str | Path) -> tuple[Path, dict]:
    """The file ``path`` (or the shipped scenario of that name) and its parsed TOML;
    raises :class:`ScenarioError` when it cannot be found, read or parsed."""
    from pycontrol.resources import ResourceError, scenario_file

    try:
        path = scenario_file(path)
    except ResourceError as exc:
        raise ScenarioError([str(exc)]) from None
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError([f"{source}: cannot read: {exc.strerror or exc}"]) from None
    except UnicodeDecodeError as exc:
        raise ScenarioError([f"{source}: not UTF-8 text: {exc.reason}"]) from None
    try:
        return path, tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError([f"{source}: bad TOML: {exc}"]) from None


def load(path: str | Path, *, fmu=None) -> Scenario:
    """Read and validate one scenario file (a path, or a shipped scenario's name); raises
    :class:`ScenarioError` listing every problem. ``fmu``: see :func:`parse`."""
    path, document = read_toml(path)
    scenario = parse(document, source=str(path), base_dir=path.parent, fmu=fmu)
    if scenario.name is None:
        scenario = scenario.model_copy(update={"name": path.stem})
    return scenario


def schema_markdown() -> str:
    """Every scenario key as Markdown tables, one per table of the file (for the README)."""
    return tables_markdown([
        ("(top level)", Scenario), ("[path], kind = \"circle\"", CirclePath),
        ("[path], kind = \"training_curve\"", TrainingCurvePath),
        ("[path], kind = \"polyline\"", PolylinePath), ("[path], kind = \"csv\"", CsvPath),
        ("path.corner", CornerRule), ("[timing]", Timing), ("[limits]", Limits),
        ("[plant]", Plant), ("[nominal]", Nominal), ("[simulation]", Simulation),
        ("[controllers]", Controllers), ("[training]", Training), ("training.design", TrainingDesign)])


def tables_markdown(tables: list[tuple[str, type[BaseModel]]]) -> str:
    """Markdown tables of the keys of ``(title, model)`` pairs (``[plant]`` with its text on
    the parameters it takes by name)."""
    out = []
    for title, model in tables:
        out.append(f"**{title}**")
        out.append("")
        if model is Plant:
            out.append("Besides `modelica`: any parameter of the plant's package by name (docs/arm-parameters.md "
                       "for the shipped one; `pycontrol info DIR` lists a package's), SI units; names and values "
                       "are checked against the package's declarations, or against the modelDescription of the "
                       "FMU given with `--fmu`: declared min and max, and > 0 where the description says so.")
            out.append("")
        out += ["| key | default | meaning |", "|---|---|---|"]
        for name, field in model.model_fields.items():
            if field.is_required():
                default = "required"
            elif field.default_factory is not None:
                default = "see below" if isinstance(field.default_factory(), BaseModel) else \
                    f"`{field.default_factory()!r}`"
            else:
                default = f"`{field.default!r}`"
            out.append(f"| `{name}` | {default} | {field.description or ''} |")
        out.append("")
    return "\n".join(out).strip() + "\n"
