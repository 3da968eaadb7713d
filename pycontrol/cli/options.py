"""What the commands share: the options (:data:`SHARED_OPTIONS`, one definition, so the
names, defaults and help are the same everywhere) and the helpers that add them to a
parser; what the options resolve to (the cache, the plant FMU, the ``--set`` overrides,
the scenarios loaded and checked); and the lines on stderr (progress, notes, warnings) at
the verbosity ``--quiet``/``--verbose`` set."""

from __future__ import annotations

import argparse
import sys
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from pycontrol.errors import ContourError

#: 0 quiet (no progress or notes on stderr), 1 normal, 2 verbose (the library's progress
#: lines too); set by ``--quiet``/``--verbose``.
_verbosity = 1


def _cache(args: argparse.Namespace):
    """The :class:`pycontrol.cache.Cache` the options ask for (None with ``--no-cache``)."""
    from pycontrol.cache import Cache

    return None if getattr(args, "no_cache", False) else Cache(args.cache)


def _fmu_path(args: argparse.Namespace) -> Path:
    """The plant FMU the options name: ``--fmu``, else the FMU of the shipped Modelica
    source from the cache folder (``--cache``), built there once (with ``--no-cache``:
    built into a temporary folder)."""
    from pycontrol.cache import Cache
    from pycontrol.plant import default_fmu

    if getattr(args, "fmu", None):
        return Path(args.fmu)
    if getattr(args, "no_cache", False):
        from pycontrol.plant.fmu_cache import temporary_fmu

        return temporary_fmu(log=_say)
    return default_fmu(Cache(args.cache), log=_say)


def _fmu_given(args: argparse.Namespace) -> Path | None:
    """The FMU ``--fmu`` names, or None (each scenario's plant package gives its own)."""
    return Path(args.fmu) if getattr(args, "fmu", None) else None


def _plant_fmu(args: argparse.Namespace, scenario) -> Path:
    """The plant FMU a scenario runs on: ``--fmu``, else its plant package's, from the
    cache folder (``--cache``; with ``--no-cache`` built into a temporary folder)."""
    from pycontrol.experiment.builders import plant_fmu

    return plant_fmu(scenario, fmu=_fmu_given(args), cache=_cache(args), log=_say)


def _positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer >= 1")
    return value


def _say(line: str) -> None:
    """A progress line or note on stderr (not with ``--quiet``)."""
    if _verbosity >= 1:
        print(line, file=sys.stderr, flush=True)


def _warn(line: str) -> None:
    """A warning on stderr (always)."""
    print(line, file=sys.stderr, flush=True)


def _detail(line: str) -> None:
    """A library progress line, on stderr with ``--verbose`` only."""
    if _verbosity >= 2:
        print(line, file=sys.stderr, flush=True)


def _folder_name(name: str) -> str:
    """The output folder of a scenario or sweep named ``name`` (as ``run`` writes
    ``DIR/<scenario>``)."""
    return str(name)


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The ``--set KEY=VALUE`` scenario overrides (dotted keys, as sweeps use)."""
    from pycontrol.experiment.overrides import parse_assignments

    return parse_assignments(getattr(args, "set", None))


def _load_one(file, fmu, overrides: dict[str, Any] | None = None) -> tuple:
    """(folder, scenario) of one scenario file; :class:`ContourError` listing its problems."""
    scenarios, problems = _load_all([file], fmu, overrides)
    if problems:
        raise ContourError("\n".join(problems))
    base_dir, scenario, _ = scenarios[0]
    return base_dir, scenario


#: A check that takes longer than this [s] says on stderr what it is doing.
SLOW_CHECK_S = 1.0


@contextmanager
def _slow_note(line: str):
    """Say ``line`` (a progress line, :func:`_say`) if the block takes longer than
    ``SLOW_CHECK_S``; nothing for a quick one."""
    timer = threading.Timer(SLOW_CHECK_S, _say, args=(line,))
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


def _load_all(files, fmu, overrides: dict[str, Any] | None = None) -> tuple[list, list[str]]:
    """Every scenario loaded (``overrides``, dotted key -> value, set first; validated
    against ``fmu`` (None: each one's plant package), its ranges checked before any training:
    :mod:`pycontrol.experiment.ranges`), and every problem; warnings and notes are
    printed."""
    from pycontrol.experiment.builders import plant_parameter_info
    from pycontrol.experiment.forecast import ignored_keys, torque_findings
    from pycontrol.experiment.overrides import load
    from pycontrol.experiment.ranges import range_findings
    from pycontrol.experiment.scenario import ScenarioError
    from pycontrol.resources import scenario_file

    scenarios, problems = [], []
    for name in files:
        with _slow_note(f"{name}: checking (the Modelica package's parameters, the paths, the training motions' "
                        "ranges and torques; a new package or motion takes longer the first time) ..."):
            try:
                scenario = load(name, fmu=fmu, overrides=overrides)
            except ScenarioError as exc:
                problems += exc.problems
                continue
            base_dir = scenario_file(name).parent
            try:
                parameters = plant_parameter_info(scenario, fmu=fmu)
                findings = range_findings(scenario, base_dir=base_dir, fmu_parameters=parameters)
                forecast = ignored_keys(scenario, source=str(name)) + torque_findings(
                    scenario, base_dir=base_dir, fmu_parameters=parameters, source=str(name))
            except ContourError as exc:  # a motion that cannot be built: the scenario's own problem
                problems.append(f"{name}: {exc}")
                continue
        errors = [f.line(str(name)) for f in findings if f.level == "error"]
        errors += [line for level, line in forecast if level == "error"]
        for level, line in forecast:
            if level != "error":
                (_warn if level == "warning" else _say)(line)
        for finding in findings:
            if finding.level != "error":
                (_warn if finding.level == "warning" else _say)(finding.line(str(name)))
        if errors:
            problems += errors
        else:
            scenarios.append((base_dir, scenario, name))
    return scenarios, problems


def _progress(total: int, desc: str):
    """A tqdm bar on a terminal, nothing otherwise."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, disable=not sys.stderr.isatty() or _verbosity == 0, leave=False, unit="step")


#: The options commands share: name -> (argparse keywords, the commands that take it).
#: One definition, so the names, defaults and help are the same everywhere (docs/cli.md
#: lists them; tests/test_cli.py checks the two and every command's ``--help``).
SHARED_OPTIONS: dict[str, dict[str, Any]] = {
    "--fmu": dict(default=None, metavar="PATH",
                  help="plant FMU (default: the FMU of the shipped Modelica source, built into the cache)"),
    "--cache": dict(default=None, metavar="DIR",
                    help="cache folder of the plant FMU, compiled kernels and trained networks (default: "
                         "$PYCONTROL_CACHE, else ~/.cache/pycontrol)"),
    "--no-cache": dict(action="store_true",
                       help="neither read nor write cached results: networks are trained anew, the default FMU is "
                            "built into a temporary folder (compiled kernels, code, are still cached)"),
    "--jobs": dict(type=_positive_int, default=None, metavar="N",
                   help="worker processes (default: the cores this process may use)"),
    "--set": dict(action="append", default=None, metavar="KEY=VALUE",
                  help="override a scenario key by its dotted name, as sweeps do (plant.D1=8.0, timing.period=2, "
                       "path.centre[0]=0.3); a TOML value, else a string; repeatable"),
    "--quiet": dict(action="store_true", help="no progress or notes on stderr (warnings and errors still)"),
    "--verbose": dict(action="store_true", help="the library's progress lines on stderr too"),
}


def _add(p, name: str, **changes) -> None:
    """Add shared option ``name`` (:data:`SHARED_OPTIONS`) to parser ``p``."""
    keywords = {**SHARED_OPTIONS[name], **changes}
    flags = {"--quiet": ("-q", "--quiet"), "--verbose": ("-v", "--verbose")}.get(name, (name,))
    p.add_argument(*flags, **keywords)


def _cache_options(p) -> None:
    """``--cache`` and ``--no-cache``."""
    _add(p, "--cache")
    _add(p, "--no-cache")


def _platforms_option(p) -> None:
    """``--platforms``: the binaries the FMUs carry."""
    p.add_argument("--platforms", default=None, metavar="LIST",
                   help="comma-separated platforms to carry binaries for, of x86_64-linux, x86_64-windows, "
                        "aarch64-linux (default: all this machine can build; the cross compilers come from "
                        "scripts/install-tools.sh; docs/platforms.md)")


def _fmu_options(p) -> None:
    """``--fmu``, ``--cache`` and ``--no-cache``."""
    _add(p, "--fmu")
    _cache_options(p)


def _scenario_argument(p, *, many: bool = False) -> None:
    """The positional scenario: ``files`` (one or more) with ``many``, else ``file``; and
    ``--set``."""
    if many:
        p.add_argument("files", nargs="+", metavar="SCENARIO", help="scenario TOML files or shipped scenario names")
    else:
        p.add_argument("file", metavar="SCENARIO", help="scenario TOML file or shipped scenario name")
    _add(p, "--set")


def _out_option(p, default: str, *, metavar: str = "DIR", what: str = "output folder") -> None:
    """``--out``: every default is under ``results/`` (but build-fmu's ``fmus/``), named
    after the scenario or sweep where there is one; ``default`` is what the help shows (a
    literal path, or one with SCENARIO/SWEEP/SOURCE the command fills in: the option's
    value is then None)."""
    literal = not any(word in default for word in ("SCENARIO", "SWEEP", "SOURCE"))
    p.add_argument("--out", default=default if literal else None, metavar=metavar,
                   help=f"{what} (default: {default})")

