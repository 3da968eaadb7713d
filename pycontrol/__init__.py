"""pycontrol: high-precision contour control of a two-link servo arm.

Layers, in the direction data flows (see the README's layout section):
``plant`` (the arm: Modelica source, FMU, simulation), ``model`` (the controller's nominal
model), ``motion`` (paths and time laws: realizable objective trajectories), ``learning``
(the Gaussian network and its fits), ``control`` (feedforward controllers, driving the
plant, teaching), ``experiment`` (scenarios, the controller registry, the cached training
stage, the runner, reports, Table 1), ``cli``.

The Python API mirrors the command line (docs/api.md): :func:`load_scenario`,
:func:`validate`, :func:`run`, :func:`train`, :func:`identify`, :func:`export`,
:func:`simulate`, :func:`sweep`, :func:`build_fmu`, and :class:`Cache`. Each is a thin wrapper over the
library, imported when called, so ``import pycontrol`` stays fast.

The cache
---------
Every function that can reuse work takes ``cache``: :data:`DEFAULT_CACHE` (the default:
``Cache()``, i.e. ``$PYCONTROL_CACHE``, else ``~/.cache/pycontrol``), a :class:`Cache`, a
folder, or None (nothing is read or written: networks are trained anew and the default
plant FMU is built into a temporary folder). The cache is passed explicitly to everything
that uses it, the compiled kernels included (:func:`pycontrol.cache.using`), as the CLI's
``--cache`` does; neither changes ``os.environ`` (but for the worker processes of a sweep,
which find it through ``$PYCONTROL_CACHE``). With ``cache=None`` the compiled kernels, which
are code and not results, still go to the default cache folder.
"""

from __future__ import annotations

import functools
import os
import sys
import types
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, ParamSpec, TypeVar, Union, cast

if TYPE_CHECKING:
    import numpy as np

    from pycontrol.cache import Cache as Cache
    from pycontrol.experiment.runner import ScenarioResult
    from pycontrol.experiment.scenario import Scenario
    from pycontrol.experiment.sweep import SweepResult
    from pycontrol.export.system import Export
    from pycontrol.learning.artifact import Artifact
    from pycontrol.learning.identify import IdentifiedModel
    from pycontrol.plant.table import ResultTable

__version__ = "0.3.0"
__all__ = ["Cache", "DEFAULT_CACHE", "LoadedScenario", "__version__", "build_fmu", "export", "identify",
           "load_scenario", "run", "simulate", "sweep", "train", "validate"]


class _DefaultCache:
    """The type of :data:`DEFAULT_CACHE`."""

    _instance: "_DefaultCache | None" = None

    def __new__(cls) -> "_DefaultCache":
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "pycontrol.DEFAULT_CACHE"


#: The default of every ``cache=`` argument: ``Cache()``, the environment's folder
#: (``$PYCONTROL_CACHE``, else ``~/.cache/pycontrol``), resolved when the call is made.
DEFAULT_CACHE = _DefaultCache()

#: What a ``cache=`` argument takes (see the module docstring).
CacheLike = Union["Cache", str, "os.PathLike[str]", _DefaultCache, None]
#: A file or folder argument.
PathArg = Union[str, "os.PathLike[str]"]
#: A scenario argument: a file path, a shipped scenario's name, a :class:`LoadedScenario`,
#: or a :class:`~pycontrol.experiment.scenario.Scenario` (with ``base_dir``).
ScenarioLike = Union[str, "os.PathLike[str]", "LoadedScenario", "Scenario"]
Log = Callable[[str], None]


def __getattr__(name: str) -> Any:
    if name == "Cache":  # imported on first use: pycontrol.Cache is pycontrol.cache.Cache
        from pycontrol.cache import Cache

        return Cache
    raise AttributeError(f"module 'pycontrol' has no attribute {name!r}")


@dataclass(frozen=True)
class LoadedScenario:
    """A validated scenario and the folder its files are resolved against.

    Attributes
    ----------
    scenario : the :class:`~pycontrol.experiment.scenario.Scenario`.
    base_dir : the folder of the scenario file: the CSV paths, plans and saved networks
        it names are relative to it (whatever the current folder is).
    source : the file it was read from.
    overrides : the ``set=`` overrides applied (dotted key -> value).

    Other attributes are the scenario's (``loaded.name``, ``loaded.timing``, ...).
    """

    scenario: "Scenario"
    base_dir: Path
    source: Path
    overrides: Mapping[str, Any]

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name == "scenario":  # copy, pickle: not the scenario's
            raise AttributeError(name)
        return getattr(self.scenario, name)


def _cache(cache: CacheLike) -> "Cache | None":
    from pycontrol.cache import Cache

    if cache is DEFAULT_CACHE:
        return Cache()
    if isinstance(cache, str) and cache == "default":  # the string sentinel of 0.2.0
        import warnings

        warnings.warn('cache="default" is deprecated: use pycontrol.DEFAULT_CACHE (the default) or '
                      "pycontrol.Cache()", DeprecationWarning, stacklevel=3)
        return Cache()
    if cache is None or isinstance(cache, Cache):
        return cache
    if isinstance(cache, (str, os.PathLike)):
        return Cache(Path(cache))
    raise TypeError(f"cache: expected pycontrol.Cache, a folder, pycontrol.DEFAULT_CACHE or None, "
                    f"got {type(cache).__name__}")


@contextmanager
def _using(cache: "Cache | None") -> Iterator[None]:
    """``cache`` passed to what has no cache argument (the compiled kernels)."""
    from pycontrol.cache import using

    with using(cache):
        yield


_P = ParamSpec("_P")
_R = TypeVar("_R")


def _in_cache(function: Callable[_P, _R]) -> Callable[_P, _R]:
    """Run ``function`` with its ``cache=`` argument passed to what has no cache argument
    (:func:`pycontrol.cache.using`), its imports included: a module that reads the cache
    when imported (the derived dynamics) reads the caller's."""
    @functools.wraps(function)
    def wrapper(*args: _P.args, **kwargs: _P.kwargs) -> _R:
        with _using(_cache(kwargs.get("cache", DEFAULT_CACHE))):  # type: ignore[arg-type]
            return function(*args, **kwargs)
    return wrapper


def _trainable(kind: Any) -> bool:
    """Whether a registry kind's controller has a network that is trained."""
    return bool(kind.learned and kind.network is not None and kind.network.trained)


def _fmu(fmu: str | os.PathLike | None, cache: "Cache | None") -> Path:
    """The FMU of :func:`simulate`: ``fmu``, else the shipped package's, from ``cache``
    (None: built into a temporary folder, once per process)."""
    if fmu is not None:
        return Path(fmu)
    if cache is None:
        from pycontrol.plant.fmu_cache import temporary_fmu

        return temporary_fmu()
    from pycontrol.plant import default_fmu

    return default_fmu(cache)


def _plant_fmu(loaded: "LoadedScenario", fmu: str | os.PathLike | None, cache: "Cache | None") -> Path:
    """The FMU a scenario runs on: ``fmu``, else its plant package's, from ``cache``
    (None: built into a temporary folder)."""
    from pycontrol.experiment.builders import plant_fmu

    return plant_fmu(loaded.scenario, fmu=fmu, cache=cache)


def load_scenario(scenario: "PathArg | LoadedScenario", *, set: Mapping[str, Any] | None = None,
                  fmu: str | os.PathLike | None = None) -> LoadedScenario:
    """Read and validate a scenario file (``pycontrol validate``) and keep its folder.

    Parameters
    ----------
    scenario : a scenario file path or a shipped scenario's name (``pycontrol scenarios``).
        A :class:`LoadedScenario` is returned as it is (its overrides stay).
    set : scenario keys to override by their dotted names, as ``--set`` and sweeps do
        (``{"plant.D1": 8.0, "timing.period": 2.0}``).
    fmu : the plant FMU the scenario is checked against (default: the shipped source's).

    Raises
    ------
    pycontrol.experiment.scenario.ScenarioError
        Every problem of the file, by key.
    """
    from pycontrol.experiment.overrides import load
    from pycontrol.resources import scenario_file

    if isinstance(scenario, LoadedScenario):
        return scenario
    loaded = load(os.fspath(scenario), fmu=fmu, overrides=set)
    file = scenario_file(os.fspath(scenario))
    return LoadedScenario(scenario=loaded, base_dir=file.parent.resolve(), source=file, overrides=dict(set or {}))


def _loaded(scenario: ScenarioLike, set: Mapping[str, Any] | None, fmu: PathArg | None,
            base_dir: PathArg | None) -> LoadedScenario:
    from pycontrol.experiment.scenario import Scenario

    if isinstance(scenario, Scenario):
        if set:
            raise TypeError("set= applies to a scenario file; a Scenario object is already validated")
        folder = Path(base_dir if base_dir is not None else ".").resolve()
        return LoadedScenario(scenario=scenario, base_dir=folder, source=folder / "<Scenario object>", overrides={})
    if isinstance(scenario, LoadedScenario) and set:
        raise TypeError("set= applies when loading: pass it to load_scenario")
    return load_scenario(scenario, set=set, fmu=fmu)


@_in_cache
def validate(scenario: ScenarioLike, *, set: Mapping[str, Any] | None = None,
             fmu: str | os.PathLike | None = None, cache: CacheLike = DEFAULT_CACHE,
             base_dir: str | os.PathLike | None = None) -> LoadedScenario:
    """Validate a scenario as ``pycontrol validate`` does: its keys, its plant against the
    FMU, and its test motion against the networks' input ranges
    (:mod:`pycontrol.experiment.ranges`); returns it loaded.

    Parameters
    ----------
    scenario, set : as :func:`load_scenario`; or a
        :class:`~pycontrol.experiment.scenario.Scenario` with ``base_dir``.
    fmu : the plant FMU (default: the FMU of the scenario's plant package, from ``cache``).
    cache : see the module docstring.
    base_dir : the folder a Scenario object's files are relative to (default: the current
        folder); a file's is its own folder.

    Raises
    ------
    pycontrol.experiment.scenario.ScenarioError
        Every problem found, before anything runs.
    """
    from pycontrol.experiment.builders import plant_parameter_info
    from pycontrol.experiment.ranges import range_findings
    from pycontrol.experiment.scenario import ScenarioError

    resolved = _cache(cache)
    with _using(resolved):
        loaded = _loaded(scenario, set, fmu, base_dir)
        findings = range_findings(loaded.scenario, base_dir=loaded.base_dir,
                                  fmu_parameters=plant_parameter_info(loaded.scenario, fmu=fmu))
    errors = [f.line(str(loaded.name)) for f in findings if f.level == "error"]
    if errors:
        raise ScenarioError(errors)
    return loaded


@_in_cache
def run(scenario: ScenarioLike, out: str | os.PathLike | None = None, *, set: Mapping[str, Any] | None = None,
        fmu: str | os.PathLike | None = None, cache: CacheLike = DEFAULT_CACHE, log: Log | None = None,
        base_dir: str | os.PathLike | None = None,
        plots: Literal["none", "summary", "all"] = "all") -> "ScenarioResult":
    """Run one scenario (``pycontrol run``) and return its
    :class:`~pycontrol.experiment.runner.ScenarioResult`: ``result.as_array()`` (controller
    -> NumPy structured array), ``result.write_csv(folder)``, ``result.to_dataframe()``
    (with pandas), ``result.summary()``.

    Parameters
    ----------
    scenario : a file path, a shipped scenario's name (e.g. ``"table1_case1"``), a
        :class:`LoadedScenario` (its files resolved against its folder), or a
        :class:`~pycontrol.experiment.scenario.Scenario` (against ``base_dir``).
    out : folder to write the outputs into (``summary.json``, CSV, plots, networks), or
        None to write nothing.
    set : dotted scenario keys to override (as ``--set``).
    fmu : plant FMU path (default: the FMU of the scenario's plant package, built once).
    cache : see the module docstring.
    log : callable taking progress lines, or None.
    base_dir : see :func:`validate`.
    plots : str
        With ``out``, the pictures to draw (as ``--plots``): ``"all"``, ``"summary"``
        (contour.png and error.png) or ``"none"``
        ([`ScenarioResult.write`][pycontrol.experiment.runner.ScenarioResult.write]).

    Raises
    ------
    pycontrol.experiment.scenario.ScenarioError
        The scenario is invalid (every problem listed), or its test motion leaves a
        network's input range (:mod:`pycontrol.experiment.ranges`) and
        ``controllers.out_of_range`` is ``"error"``; both found before anything runs.
    """
    from pycontrol.experiment.runner import run_scenario

    resolved = _cache(cache)
    with _using(resolved):
        loaded = validate(scenario, set=set, fmu=fmu, cache=resolved, base_dir=base_dir)
        result = run_scenario(loaded.scenario, base_dir=loaded.base_dir, fmu=fmu, plant_cache=resolved, cache=resolved,
                              log=log)
    if out is not None:
        result.write(Path(out), plots=plots)
    return result


@_in_cache
def train(scenario: ScenarioLike, out: str | os.PathLike | None = None, *, set: Mapping[str, Any] | None = None,
          fmu: str | os.PathLike | None = None, cache: CacheLike = DEFAULT_CACHE, log: Log | None = None,
          base_dir: str | os.PathLike | None = None) -> dict[str, "Artifact"]:
    """Train the networks of a scenario's learned controllers, or take them from the cache
    (``pycontrol train``); returns controller name -> network, and with ``out`` saves each
    as ``out/<controller>.json`` (a scenario can name it in ``controllers.networks``).

    Parameters
    ----------
    scenario : as :func:`run`.
    out : the folder to save the networks into, or None.
    set : dotted scenario keys to override (as ``--set``).
    fmu : plant FMU path (default: the FMU of the scenario's plant package).
    cache : see the module docstring.
    log : callable taking progress lines, or None.
    base_dir : see :func:`validate`.

    Raises
    ------
    pycontrol.experiment.scenario.ScenarioError
        The scenario is invalid, or has no controller to train.
    """
    from pycontrol.experiment.registry import kind
    from pycontrol.experiment.runner import Session
    from pycontrol.experiment.scenario import ScenarioError
    from pycontrol.plant import Fmu

    resolved = _cache(cache)
    with _using(resolved):
        loaded = validate(scenario, set=set, fmu=fmu, cache=resolved, base_dir=base_dir)
        fmu_path = _plant_fmu(loaded, fmu, resolved)
        names = [n for n in loaded.controllers.compare if _trainable(kind(n)) and n not in loaded.controllers.networks]
        if not names:
            raise ScenarioError([f"{loaded.source}: no controller to train in controllers.compare"])
        networks = {}
        with Fmu(fmu_path) as plant:
            session = Session(loaded.scenario, base_dir=loaded.base_dir, fmu=plant, cache=resolved, log=log)
            for name in names:
                networks[name] = session.network(name)[0]
    if out is not None:
        for name, network in networks.items():
            network.save(Path(out) / f"{name}.json")
    return networks


@_in_cache
def identify(source: "ScenarioLike | Sequence[PathArg]", out: str | os.PathLike | None = None, *,
             set: Mapping[str, Any] | None = None, fmu: str | os.PathLike | None = None,
             cache: CacheLike = DEFAULT_CACHE, nominal: PathArg | None = None,
             tau_max: Sequence[float] | None = None, columns: Mapping[str, str] | None = None,
             units: Mapping[str, str] | None = None, identification: str = "output_error",
             log: Log | None = None) -> "IdentifiedModel":
    """Identify the arm's physical parameters (``pycontrol identify``) from a scenario
    (its training motions on the plant, cached like a training) or from CSV logs of one
    arm (docs/logs.md): one parameter set for all the logs, by output error from the
    equation-error start. With ``out`` the result is saved there (JSON).

    Parameters
    ----------
    source : ScenarioLike or list of paths
        A scenario (as [run][pycontrol.run]; it needs a ``[training]`` table), a CSV log,
        or a list of CSV logs.
    out : str or PathLike, optional
        The JSON file to write.
    set : Mapping, optional
        Dotted scenario keys to override (a scenario source).
    fmu : str or PathLike, optional
        Plant FMU path (a scenario source; default: its plant package's).
    cache : CacheLike
        See the module docstring.
    nominal : PathArg, optional
        With logs: the scenario whose nominal model is the start and whose
        ``limits.tau_max`` are the torque limits (default: the Modelica defaults).
    tau_max : Sequence of float, optional
        With logs: the torque limits [N.m] (overrides ``nominal``'s).
    columns, units : Mapping, optional
        With logs: role -> header, quantity -> unit (docs/logs.md).
    identification : str
        With logs: ``"output_error"`` (default) or ``"equation_error"``.
    log : Log, optional
        Callable taking progress lines.

    Returns
    -------
    IdentifiedModel
        The identification; its ``report()`` says the noise level and the residual.
    """
    from pycontrol.errors import ContourError

    resolved = _cache(cache)
    with _using(resolved):
        files = [Path(p) for p in source] if isinstance(source, (list, tuple)) else \
            [Path(source)] if isinstance(source, (str, os.PathLike)) and Path(source).suffix.lower() == ".csv" else []
        if files:
            from pycontrol.experiment.builders import log_start
            from pycontrol.learning.logs import read_logs
            from pycontrol.learning.output_error import identify_logs

            model, limits = log_start(None if nominal is None else load_scenario(nominal).scenario)
            samples = read_logs(files, columns=dict(columns or {}), units=dict(units or {}))
            result = identify_logs(model, samples, tau_max=tuple(tau_max) if tau_max is not None else limits,
                                   method=identification, metadata={"logs": [str(f) for f in files]}, log=log)
        else:
            from pycontrol.experiment.runner import Session
            from pycontrol.plant import Fmu

            if isinstance(source, (list, tuple)):  # (an empty list of logs)
                raise ContourError("identify: no log given")
            loaded = validate(cast(ScenarioLike, source), set=set, fmu=fmu, cache=resolved)
            fmu_path = _plant_fmu(loaded, fmu, resolved)
            if loaded.training is None:
                raise ContourError(f"{loaded.source}: training: missing: identification drives the training motions")
            with Fmu(fmu_path) as plant:
                session = Session(loaded.scenario, base_dir=loaded.base_dir, fmu=plant, cache=resolved, log=log)
                result = session.network("identified")[0]
    if out is not None:
        result.save(Path(out))
    return result


@_in_cache
def export(scenario: ScenarioLike, out: str | os.PathLike, *, controller: str = "gnn",
           set: Mapping[str, Any] | None = None, fmu: str | os.PathLike | None = None,
           cache: CacheLike = DEFAULT_CACHE, log: Log | None = None) -> "Export":
    """Export a scenario's controller and plant as FMUs and an SSP system into ``out``
    (``pycontrol export``; :func:`pycontrol.export.system.export_scenario`).

    Parameters
    ----------
    scenario : as :func:`run`.
    out : the folder to write.
    controller : any registry name (default ``"gnn"``, the project's default).
    set : dotted scenario keys to override (as ``--set``).
    fmu : a plant FMU from elsewhere to train on and export (default: both FMI versions
        built from the scenario's plant package); the other FMI version and the SSP system
        are then left out unless they can be made from it (the export says so).
    cache : see the module docstring.
    log : callable taking progress lines, or None.
    """
    import atexit
    import shutil
    import tempfile

    from pycontrol.cache import Cache
    from pycontrol.export.system import export_scenario

    resolved = _cache(cache)
    with _using(resolved):
        loaded = validate(scenario, set=set, fmu=fmu, cache=resolved)
        if resolved is not None:
            fmu_cache = resolved
        else:  # the plant archives of both FMI versions, built into a temporary folder
            folder = tempfile.mkdtemp(prefix="pycontrol-export-")
            atexit.register(shutil.rmtree, folder, True)
            fmu_cache = Cache(folder)
        return export_scenario(loaded.scenario, out_dir=Path(out), base_dir=loaded.base_dir, controller=controller,
                               fmu_cache=fmu_cache, network_cache=resolved, log=log,
                               plant_fmu=Path(fmu) if fmu is not None else None)


@_in_cache
def build_fmu(out: PathArg | None = None, *, modelica: PathArg | None = None, model: str | None = None,
              fmi_version: int = 3, platforms: str | Sequence[str] | None = None,
              cache: CacheLike = DEFAULT_CACHE) -> Path:
    """Build the plant FMU of a Modelica package (``pycontrol build-fmu``), through the
    cache: an unchanged package is built once per cache folder.

    Parameters
    ----------
    out : str or PathLike or None
        Where to copy the FMU; None: return the cache's file (with ``cache=None``, a file
        in a temporary folder removed at exit).
    modelica : str or PathLike or None
        The package folder (holding ``package.mo``), e.g. ``"my_arm/ContourArm"``; None:
        the shipped ``ContourArm``.
    model : str or None
        The top model inside the package (default ``ServoArm``).
    fmi_version : int
        3 (default) or 2.
    platforms : str or sequence of str or None
        The binaries it carries (default all this machine can build).
    cache : CacheLike
        See the module docstring.

    Raises
    ------
    pycontrol.errors.ModelError
        The package breaks the FMU contract or does not translate (the file and line).
    """
    from pycontrol.cache import atomic_write
    from pycontrol.plant import default_fmu
    from pycontrol.plant.fmu.build import build_fmu as build
    from pycontrol.plant.fmu_cache import temporary_fmu
    from pycontrol.plant.package import ModelicaPackage

    package = ModelicaPackage.at(modelica, model, where="modelica")
    resolved = _cache(cache)
    if resolved is None:
        if out is not None:
            return build(Path(out), fmi_version=fmi_version, modelica=package, platforms=platforms, objects=None)
        return temporary_fmu(fmi_version, modelica=package)
    built = default_fmu(resolved, fmi_version=fmi_version, platforms=platforms, modelica=package)
    return built if out is None else atomic_write(Path(out), built.read_bytes())


@_in_cache
def simulate(fmu: str | os.PathLike | None = None, *, input: "str | os.PathLike | np.ndarray | None" = None,
             start_values: Mapping[str, Any] | None = None, start_time: float | None = None,
             stop_time: float | None = None, step_size: float | None = None,
             output_interval: float | None = None, relative_tolerance: float | None = None,
             solver: str = "CVode", output: Sequence[str] | None = None, fmi_type: str | None = None,
             cache: CacheLike = DEFAULT_CACHE) -> "ResultTable":
    """Simulate an FMU with fmpy (``pycontrol simulate``; :func:`fmpy.simulate_fmu` with the
    same arguments) and return a :class:`~pycontrol.plant.table.ResultTable`:
    ``table["q1"]``, ``table.as_array()`` (a NumPy structured array, as fmpy returns),
    ``table.write_csv(path)``, ``table.to_dataframe()`` (with pandas).

    Parameters
    ----------
    fmu : the FMU (default: the plant of the shipped Modelica source, from ``cache``).
    input : an input CSV (time first, ``t[s]`` or ``time``, then the inputs, ``u1[rad]`` or
        ``u1``; other columns are left out) or a structured array.
    start_values : variable name -> start value.
    start_time, stop_time, step_size, output_interval, relative_tolerance, solver, output, fmi_type :
        as :func:`fmpy.simulate_fmu` (None: the FMU's default experiment).
    cache : see the module docstring.
    """
    import numpy as np

    from pycontrol.plant.fmpy_run import simulate_fmu

    resolved = _cache(cache)
    with _using(resolved):
        fmu_path = _fmu(fmu, resolved)
    return simulate_fmu(fmu_path, input=input if input is None or isinstance(input, np.ndarray) else Path(input), start_values=start_values, start_time=start_time,
                        stop_time=stop_time, step_size=step_size, output_interval=output_interval,
                        relative_tolerance=relative_tolerance, solver=solver, output=output, fmi_type=fmi_type)


@_in_cache
def sweep(file: str | os.PathLike, out: str | os.PathLike, *, set: Mapping[str, Any] | None = None,
          fmu: str | os.PathLike | None = None, cache: CacheLike = DEFAULT_CACHE, jobs: int | None = None,
          scheduler: str | None = None, resume: bool = False, log: Log | None = None) -> "SweepResult":
    """Run every point of a sweep file on Dask (``pycontrol sweep``;
    :func:`pycontrol.experiment.sweep.run_sweep`): ``out/sweep.csv``, plots, per-point
    outputs. ``set`` overrides the scenario keys every point shares; ``jobs`` is the local
    cluster's worker processes, ``scheduler`` an existing one's address. The worker processes find the cache folder through ``$PYCONTROL_CACHE``,
    set for the call and restored after.

    Parameters
    ----------
    file : a sweep file (a scenario file with a ``[sweep]`` table) or a shipped name.
    out : the output folder.
    set : dotted scenario keys to override in every point.
    fmu : plant FMU path (default: the FMU of the sweep file's plant package).
    cache : see the module docstring.
    jobs : worker processes of the local cluster (default: the cores this process may use).
    scheduler : an existing Dask scheduler's address (default: a local cluster).
    resume : keep the points ``out`` holds that were made from the same inputs.
    log : callable taking progress lines, or None.
    """
    from pycontrol.experiment.overrides import load_sweep
    from pycontrol.experiment.sweep import run_sweep

    resolved = _cache(cache)
    before = os.environ.get("PYCONTROL_CACHE")
    if resolved is not None:
        os.environ["PYCONTROL_CACHE"] = str(resolved.root)
    try:
        with _using(resolved):
            spec = load_sweep(os.fspath(file), fmu=fmu, overrides=set)
            fmu_path = _plant_fmu(spec.points[0], fmu, resolved)  # the points share the sweep file's [plant] package
            from pycontrol.experiment.table1 import default_jobs  # the one default of jobs / --jobs

            workers = jobs if jobs or scheduler else default_jobs()
            return run_sweep(spec, out=Path(out), fmu_path=fmu_path, scheduler=scheduler, workers=workers, resume=resume,
                             cache=resolved, log=log)
    finally:
        if before is None:
            os.environ.pop("PYCONTROL_CACHE", None)
        else:
            os.environ["PYCONTROL_CACHE"] = before


class _Package(types.ModuleType):
    """The type of this module: the API function :func:`export` stays ``pycontrol.export``
    when the subpackage of that name is imported (the import system sets the attribute to
    the subpackage; it stays importable, ``import pycontrol.export.system``, through
    ``sys.modules``)."""

    def __setattr__(self, name: str, value: Any) -> None:
        if name == "export" and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
