"""The commands on the plant FMU and the cache: ``build-fmu``, ``check-plant``, ``info``,
``simulate``, ``cache``. Each is ``_<command>(args) -> int`` (the exit code); its
docstring is the command's ``--help`` description; the library is imported inside, so
``--help`` stays instant."""

from __future__ import annotations

import sys
from pathlib import Path

from pycontrol.cli.options import _fmu_given, _fmu_path, _overrides, _say
from pycontrol.errors import ContourError

def _build_fmu(args) -> int:
    """Modelica package (default the shipped pycontrol/data/modelica/ContourArm; --modelica
    DIR for your own) -> pymoca -> explicit ODE -> CasADi C code -> FMI 3.0 or 2.0 FMU (Model
    Exchange + Co-Simulation). The top model must keep the FMU contract (inputs u1, u2; the
    outputs and parameters the toolkit reads, with their units); a package that breaks it,
    or that pymoca cannot translate, is refused with the file and line."""
    from pycontrol.cache import Cache, atomic_write
    from pycontrol.plant import default_fmu
    from pycontrol.plant.fmu.build import build_fmu, resolve_platforms
    from pycontrol.plant.package import ModelicaPackage

    resolve_platforms(args.platforms)  # a missing cross compiler named before any work
    package = ModelicaPackage.at(args.modelica, args.model, where="--modelica")
    out = Path(args.out)
    if args.no_cache:
        print(f"built {build_fmu(out, fmi_version=args.fmi_version, modelica=package, platforms=args.platforms, objects=None)}"
              f" from {package.label()}")
        return 0
    data = default_fmu(Cache(args.cache), fmi_version=args.fmi_version, platforms=args.platforms,
                       log=_say, modelica=package).read_bytes()
    if out.is_file() and out.read_bytes() == data:
        print(f"{out} is up to date (the FMI {args.fmi_version}.0 FMU of {package.label()})")
    else:
        print(f"built {atomic_write(out, data)} from {package.label()}")
    return 0


def _check_plant(args) -> int:
    """Simulate sine commands through the FMU's Model Exchange and Co-Simulation interfaces
    and through the CasADi reference of a Modelica package (--modelica; default the shipped
    one), and print the errors and which source was compared. The FMU records the package
    it was built from (name and digest): an FMU compared with another source fails."""
    from pycontrol.plant.package import ModelicaPackage
    from pycontrol.plant.validation import check_plant

    package = ModelicaPackage.at(args.modelica, where="--modelica")
    fmu = _fmu_path(args) if args.fmu or package.is_shipped else _package_fmu(args, package)
    report = check_plant(fmu=fmu, duration=args.duration, modelica=package)
    print(report.text())
    return 0 if report.ok else 1


def _package_fmu(args, package) -> Path:
    """The FMU of ``package`` from the cache (``--no-cache``: a temporary folder)."""
    from pycontrol.cache import Cache
    from pycontrol.plant import default_fmu
    from pycontrol.plant.fmu_cache import temporary_fmu

    if args.no_cache:
        return temporary_fmu(modelica=package, log=_say)
    return default_fmu(Cache(args.cache), modelica=package, log=_say)


def _info(args) -> int:
    """What PATH is and what is in it. An FMU: its variables, parameters with units and
    bounds, platforms (its binaries/ folders) and the Modelica source it records. A Modelica
    package folder: its top model (checked against the FMU contract), digest, inputs,
    outputs and parameters with units and bounds. A run's folder (summary.json): where the
    plant and the controllers' model come from, the plant's parameters, notes, E_rms. A scenario file or shipped name: its
    resolved settings (every key, defaults included; --set applies). A saved artifact (a
    Gaussian network, gated residual network, ILC command table or identified model, as
    pycontrol.control.artifacts.load_artifact reads them): what it is and what it was
    trained or identified on (its metadata). A cache folder (or --cache alone): its size
    and entries per kind."""
    from pycontrol.experiment import describe

    if args.path is None:
        if args.cache is None:
            raise ContourError("give PATH (an FMU, a scenario, an artifact file or a cache folder) or --cache")
        from pycontrol.cache import Cache

        print(describe.cache_text(Cache(args.cache or None)))
        return 0
    kind = describe.kind_of(args.path)
    fmu = _fmu_given(args) if kind == "scenario" else None  # a scenario's [plant]: its package, or --fmu
    print(describe.text(args.path, overrides=_overrides(args), fmu=fmu))
    return 0


def _simulate(args) -> int:
    """Simulate an FMU with fmpy (fmpy.simulate_fmu, the options of `fmpy simulate`): an
    input CSV (time first as t[s] or time, then a column per FMU input, u1[rad] or u1; a
    run CSV or a log will do: other columns are left out), start values (--set NAME=VALUE,
    FMU variables here), the stop time, and the result (the inputs, then the outputs that
    do not depend on them directly; others with --output-variables) written as CSV with
    t[s] and name[unit] headers, as run CSVs and logs, or printed. The default FMU is the
    plant of the shipped Modelica source."""
    from pycontrol.plant.fmpy_run import fmu_units, simulate_fmu
    from pycontrol.experiment.overrides import parse_value

    start_values = {}
    for item in args.set or ():
        name, sep, text = item.partition("=")
        if not sep:
            raise ContourError(f"--set {item!r}: expected NAME=VALUE (an FMU variable's start value)")
        start_values[name.strip()] = parse_value(text.strip())
    fmu = Path(args.fmu_file) if args.fmu_file else _fmu_path(args)
    try:
        result = simulate_fmu(fmu, input=args.input, start_values=start_values, start_time=args.start_time,
                              stop_time=args.stop_time, step_size=args.step_size,
                              output_interval=args.output_interval, relative_tolerance=args.relative_tolerance,
                              solver=args.solver, output=args.output_variables, fmi_type=args.interface, log=_say)
    except ContourError:
        raise
    except Exception as exc:  # fmpy's refusals (an unknown variable, a bad CSV) are bad input
        raise ContourError(f"{fmu}: {type(exc).__name__}: {exc}") from None
    units = fmu_units(fmu)
    if args.output:
        result.write_csv(args.output, units=units)
        _say(f"wrote {len(result.array)} rows of {', '.join(result.names)} to {args.output}")
    else:
        from io import StringIO

        buffer = StringIO()
        result.write_csv(buffer, units=units)
        sys.stdout.write(buffer.getvalue())
    return 0


def _cache_command(args) -> int:
    """The cache folder (--cache, else $PYCONTROL_CACHE, else ~/.cache/pycontrol): list its
    entries (kind, key, size, what each was made from), clear them (all, or --kind), or
    verify them (the size and SHA-256 check every load makes; exit 1 naming each entry that
    fails, by kind/key; --remove removes those)."""
    from pycontrol.experiment import describe
    from pycontrol.cache import Cache

    cache = Cache(args.cache)
    if args.action == "list":
        entries = [e for e in cache.entries() if args.kind is None or e["kind"] == args.kind]
        for e in entries:
            print(f"{e['kind']}/{e['key']}  {describe.size_text(int(e.get('size') or 0)):>9s}  "
                  f"{describe.record_text(e.get('record') or {})}")
        print(describe.cache_text(cache) if not args.kind else f"{len(entries)} {args.kind} entries in {cache.root}")
        return 0
    if args.action == "clear":
        removed = cache.clear(args.kind)
        print(f"removed {removed} entries from {cache.root}" + (f" ({args.kind})" if args.kind else ""))
        return 0
    problems = [p for p in cache.verify(remove=args.remove) if args.kind is None or p[0] == args.kind]
    for kind, key, problem in problems:
        print(f"{kind}/{key}: {problem}" + (" (removed)" if args.remove else ""))
    checked = len([e for e in cache.entries() if args.kind is None or e["kind"] == args.kind])
    print(f"{cache.root}: {len(problems)} bad of {checked + (len(problems) if args.remove else 0)} entries")
    return 1 if problems else 0

