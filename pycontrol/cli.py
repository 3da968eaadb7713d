"""Command line: ``pycontrol <command>`` (also ``python -m pycontrol``).

Thin by design: each sub-command parses its arguments and calls the library; imports
are lazy so ``--help`` is instant. Expected failures (bad input, refused FMU calls)
print a clear message and exit 2, never a traceback.

The options every command shares have the same names and defaults everywhere
(:data:`SHARED_OPTIONS`; docs/cli.md lists them and a test checks both): ``--out``,
``--jobs``, ``--fmu``, ``--cache``, ``--no-cache``, ``--set``, ``--quiet``, ``--verbose``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Callable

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


def _build_fmu(args) -> int:
    """Modelica (pycontrol/data/modelica/ContourArm) -> pymoca -> explicit ODE -> CasADi C
    code -> FMI 3.0 or 2.0 FMU (Model Exchange + Co-Simulation)."""
    from pycontrol.cache import Cache, atomic_write
    from pycontrol.plant import default_fmu
    from pycontrol.plant.fmu.build import build_fmu, resolve_platforms

    resolve_platforms(args.platforms)  # a missing cross compiler named before any work
    out = Path(args.out)
    if args.no_cache:
        print(f"built {build_fmu(out, fmi_version=args.fmi_version, platforms=args.platforms, objects=None)}")
        return 0
    data = default_fmu(Cache(args.cache), fmi_version=args.fmi_version, platforms=args.platforms,
                       log=_say).read_bytes()
    if out.is_file() and out.read_bytes() == data:
        print(f"{out} is up to date (the FMI {args.fmi_version}.0 FMU of the shipped Modelica source)")
    else:
        print(f"built {atomic_write(out, data)}")
    return 0


def _check_plant(args) -> int:
    """Simulate sine commands through the FMU's Model Exchange and Co-Simulation interfaces
    and through the CasADi reference, and print the errors."""
    from pycontrol.plant.validation import check_plant

    report = check_plant(fmu=_fmu_path(args), duration=args.duration)
    print(report.text())
    return 0 if report.ok else 1


def _load_one(file, fmu, overrides: dict[str, Any] | None = None) -> tuple:
    """(folder, scenario) of one scenario file; :class:`ContourError` listing its problems."""
    scenarios, problems = _load_all([file], fmu, overrides)
    if problems:
        raise ContourError("\n".join(problems))
    base_dir, scenario, _ = scenarios[0]
    return base_dir, scenario


def _load_all(files, fmu, overrides: dict[str, Any] | None = None) -> tuple[list, list[str]]:
    """Every scenario loaded (``overrides``, dotted key -> value, set first; validated
    against ``fmu``, its ranges checked before any training:
    :mod:`pycontrol.experiment.ranges`), and every problem; warnings and notes are
    printed."""
    from pycontrol.experiment.forecast import ignored_keys, torque_findings
    from pycontrol.experiment.overrides import load
    from pycontrol.experiment.ranges import range_findings
    from pycontrol.experiment.scenario import ScenarioError
    from pycontrol.plant import parameter_info
    from pycontrol.resources import scenario_file

    scenarios, problems = [], []
    for name in files:
        try:
            scenario = load(name, fmu=fmu, overrides=overrides)
        except ScenarioError as exc:
            problems += exc.problems
            continue
        base_dir = scenario_file(name).parent
        try:
            findings = range_findings(scenario, base_dir=base_dir, fmu_parameters=parameter_info(fmu))
            forecast = ignored_keys(scenario, source=str(name)) + torque_findings(
                scenario, base_dir=base_dir, fmu_parameters=parameter_info(fmu), source=str(name))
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


def _validate(args) -> int:
    """Load and validate scenario files (paths or shipped names) without running them,
    against the plant FMU's declared parameters. Exit 2 if any is invalid."""
    from pycontrol.experiment.overrides import load_sweep
    from pycontrol.experiment.scenario import ScenarioError, read_toml

    fmu_path, overrides = _fmu_path(args), _overrides(args)
    plain, problems = [], []
    for name in args.files:
        try:
            is_sweep = "sweep" in read_toml(name)[1]
            if is_sweep:
                spec = load_sweep(name, fmu=fmu_path, overrides=overrides)
                print(f"{name}: ok (sweep {spec.name}: {len(spec.points)} points over {', '.join(spec.axes)})")
        except ScenarioError as exc:
            problems += exc.problems
        else:
            if not is_sweep:
                plain.append(name)
    scenarios, more = _load_all(plain, fmu_path, overrides)
    problems += more
    for _, scenario, name in scenarios:
        print(f"{name}: ok ({scenario.name}: {scenario.path.kind}, {scenario.timing.law}; "
              f"{', '.join(scenario.controllers.compare)})")
    if problems:
        print("\n".join(problems), file=sys.stderr)
        return 2
    return 0


def _scenarios(args) -> int:
    """The scenario files shipped with the package, by name (run one with `pycontrol run
    NAME`)."""
    import tomllib

    from pycontrol.resources import shipped_scenarios

    for name, path in shipped_scenarios().items():
        document = tomllib.loads(path.read_text(encoding="utf-8"))
        kind = "sweep    " if "sweep" in document else "scenario "
        print(f"{name:20s} {kind} {document.get('description', '')}")
    print(f"(in {next(iter(shipped_scenarios().values())).parent}; run one with `pycontrol run NAME`, "
          f"a sweep with `pycontrol sweep NAME --out DIR`)")
    return 0


def _progress(total: int, desc: str):
    """A tqdm bar on a terminal, nothing otherwise."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, disable=not sys.stderr.isatty() or _verbosity == 0, leave=False, unit="step")


def _run(args) -> int:
    """Run each scenario (all are validated first) and write DIR/<scenario>/summary.json,
    one CSV per controller and PNG plots. Trained networks are cached by content and reused.
    Exit 1 if a controller failed (its error is in summary.json; the others ran)."""
    from pycontrol.experiment.runner import run_scenario
    from pycontrol.plant import Fmu

    fmu_path = _fmu_path(args)
    scenarios, problems = _load_all(args.files, fmu_path, _overrides(args))  # validate them all before running any
    if problems:
        print("\n".join(problems), file=sys.stderr)
        return 2
    out, cache = Path(args.out), _cache(args)
    failed = False
    with Fmu(fmu_path) as fmu:
        steps = sum(len(sc.controllers.compare) for _, sc, _ in scenarios)
        with _progress(steps, "scenarios") as bar:
            def log(message: str) -> None:
                _detail(message)
                bar.set_postfix_str(message[:40])
                if message.startswith("running"):
                    bar.update(1)

            for base_dir, scenario, _ in scenarios:
                result = run_scenario(scenario, base_dir=base_dir, fmu=fmu, cache=cache, log=log)
                result.write(out / scenario.name)
                print(_run_line(result, out / scenario.name))
                for name, rounds in result.training.items():
                    for line in _fit_lines(name, rounds, f"{scenario.name}: "):
                        _warn(line)
                failed |= not all(r.ok for r in result.controllers.values())
    return 1 if failed else 0


def _fit_lines(name: str, rounds, where: str = "") -> list[str]:
    """Warnings for the fits of controller ``name`` that did not converge, with what that
    means for its result (``where``: a prefix, e.g. the scenario)."""
    from pycontrol.learning.training import unconverged

    stops = unconverged(rounds)
    if not stops:
        return []
    return [f"{where}{name}: warning: the fit did not converge ({'; '.join(stops)}): the network is where the fit "
            "stopped, not a minimum of its loss, so its errors may be larger than a converged fit's would be (more "
            "training motions or rounds, or fewer network units, may help)"]


def _run_line(result, folder: Path) -> str:
    from pycontrol.experiment.registry import label
    from pycontrol.experiment.runner import SATURATION_FRACTION

    parts = []
    for name, r in result.controllers.items():
        if r.ok:
            joints = [str(j + 1) for j, use in enumerate(r.metrics.torque_use) if use >= SATURATION_FRACTION]
            parts.append(f"{name} {r.metrics.e_rms_cart_mm:.3g} mm"
                         + (f" SATURATED (joint {', '.join(joints)})" if r.saturated else ""))
        else:
            parts.append(f"{name} FAILED ({label(name)}: {r.error})")
    return f"{result.scenario.name}: E_rms (x, y): " + ", ".join(parts) + f"  -> {folder}"


def _train(args) -> int:
    """Train the networks of the scenario's learned controllers (or take them from the
    cache) and write DIR/<controller>.json; a scenario can then name these files in
    controllers.networks instead of training."""
    from pycontrol.experiment.registry import kind
    from pycontrol.experiment.runner import Session
    from pycontrol.plant import Fmu

    fmu_path = _fmu_path(args)
    try:
        base_dir, scenario = _load_one(args.file, fmu_path, _overrides(args))
    except ContourError as exc:
        print(exc, file=sys.stderr)
        return 2
    from pycontrol import _trainable

    names = [n for n in scenario.controllers.compare if _trainable(kind(n)) and n not in scenario.controllers.networks]
    if not names:
        print(f"{args.file}: no controller to train in controllers.compare", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out is not None else Path("results") / _folder_name(scenario.name) / "networks"
    with Fmu(fmu_path) as fmu:
        session = Session(scenario, base_dir=base_dir, fmu=fmu, cache=_cache(args), log=_detail)
        for name in names:
            network, fits, cached = session.network(name)
            path = network.save(out / f"{name}.json")
            print(f"{name}: {path}" + (" (from the cache)" if cached else ""))
            for line in _fit_lines(name, fits):
                _warn(line)
    return 0


def _identify(args) -> int:
    """Identify the arm's physical parameters and write them as FILE (JSON: values, standard
    errors, the parameters held at their nominal values and why, the digest of the data).
    From a scenario: the teaching patterns of its training motions on the plant (cached
    like a training). From a CSV log of a real arm (time, commands, joint angles; see
    docs/logs.md): the patterns the log gives, the model starting from the Modelica
    defaults or from --nominal SCENARIO's nominal model."""
    from pycontrol.learning.identify import identify

    source = Path(args.source)
    try:
        if source.suffix.lower() == ".csv":
            from pycontrol.learning.logs import read_log

            model = _log_model(args)
            tau = None if args.tau_max is None else tuple(float(v) for v in args.tau_max.split(","))
            patterns = read_log(source, tau_max=tau)
            result = identify(model, patterns, metadata={"log": str(source)})
        else:
            from pycontrol.experiment.runner import Session
            from pycontrol.plant import Fmu

            fmu_path = _fmu_path(args)
            base_dir, scenario = _load_one(args.source, fmu_path, _overrides(args))
            if scenario.training is None:
                raise ContourError(f"{args.source}: training: missing: identification drives the training motions")
            with Fmu(fmu_path) as fmu:
                session = Session(scenario, base_dir=base_dir, fmu=fmu, cache=_cache(args), log=_say)
                result, _, cached = session.network("identified")
    except ContourError as exc:
        print(exc if str(exc).startswith(args.source) else f"{args.source}: {exc}", file=sys.stderr)
        return 2
    print("\n".join(result.report()))
    decision = result.metadata.get("decision")
    if decision is not None and not decision["chosen"]:
        print("the identified parameters predict the held-out training motion no better than the nominal ones: "
              "the file keeps the nominal values")
    out = args.out if args.out is not None else Path("results") / Path(args.source).stem / "identified.json"
    print(f"wrote {result.save(out)}")
    return 0


def _log_model(args):
    from pycontrol.model.dynamics import NominalModel, default_parameters

    if args.nominal is None:
        return NominalModel(sign_smoothing=default_parameters()["v_fric"])
    from pycontrol.experiment.builders import controller_model

    return controller_model(_load_one(args.nominal, None)[1], default_parameters())


def _sweep(args) -> int:
    """Run every point of a sweep file (a scenario file with a [sweep] table; all points are
    validated first) as tasks on Dask distributed: a local cluster of worker processes, or
    an existing one (--scheduler). Trainings are tasks keyed by their content, so points
    that share one train it once. Writes DIR/sweep.csv (a row per point and controller),
    plots, and DIR/points/<point>/ (each point's scenario outputs). Exit 1 if a point or
    controller failed (its message is in sweep.csv; the others ran)."""
    from pycontrol.experiment.overrides import load_sweep
    from pycontrol.experiment.scenario import ScenarioError
    from pycontrol.experiment.sweep import run_sweep

    if args.workers is not None:
        _warn("pycontrol sweep: warning: --workers is deprecated, use --jobs")
        args.jobs = args.jobs or args.workers
    fmu_path = _fmu_path(args)
    try:
        spec = load_sweep(args.file, fmu=fmu_path, overrides=_overrides(args))
    except ScenarioError as exc:
        print("\n".join(exc.problems), file=sys.stderr)
        return 2
    if args.out is None:
        args.out = str(Path("results") / _folder_name(spec.name))
    try:
        from pycontrol.experiment.table1 import default_jobs  # the one default of --jobs

        jobs = args.jobs if args.jobs or args.scheduler else default_jobs()
        result = run_sweep(spec, out=args.out, fmu_path=fmu_path, scheduler=args.scheduler, workers=jobs,
                           resume=args.resume, cache=_cache(args),
                           log=None if sys.stderr.isatty() or _verbosity == 0 else _say)
    except KeyboardInterrupt:
        print(f"pycontrol sweep: interrupted; the points done are kept in {args.out}/points/ and their rows in "
              f"{args.out}/sweep.csv (--resume computes the others)", file=sys.stderr)
        return 130
    failed = result.failed
    print(f"{spec.name}: {len(spec.points)} points ({len(result.computed)} computed, "
          f"{len(spec.points) - len(result.computed)} resumed), {len(failed)} with failures"
          + (f" ({', '.join(failed)})" if failed else "") + f" -> {result.files[0]}")
    return 1 if failed else 0


def _export(args) -> int:
    """Write DIR/ServoArm.fmu (FMI 3.0) and DIR/ServoArm-fmi2.fmu (the plant),
    DIR/Controller.fmu and DIR/Controller-fmi2.fmu (the scenario's objective trajectory and
    the controller as generated C, Co-Simulation, outputs u1, u2 held per step),
    DIR/system.ssp (SSP 1.0: the FMI 2.0 controller into the FMI 2.0 plant, the scenario's
    plant parameters and initial state as parameter bindings) and DIR/export.json. The
    network comes from the cache, a saved file the scenario names, or is trained."""
    from pycontrol.cache import Cache
    from pycontrol.export.system import export_scenario
    from pycontrol.plant.fmu.build import resolve_platforms

    platforms = resolve_platforms(args.platforms)  # a missing cross compiler named before any training
    if args.no_cache:  # the plant archives of both FMI versions, built into a temporary folder
        import atexit
        import shutil
        import tempfile

        folder = tempfile.mkdtemp(prefix="pycontrol-export-")
        atexit.register(shutil.rmtree, folder, True)
        fmu_cache = Cache(folder)
    else:
        fmu_cache = Cache(args.cache)
    scenarios, problems = _load_all([args.file], _fmu_path(args), _overrides(args))
    if problems:
        print("\n".join(problems), file=sys.stderr)
        return 2
    base_dir, scenario, _ = scenarios[0]
    out = args.out if args.out is not None else Path("results") / _folder_name(scenario.name) / "export"
    export = export_scenario(scenario, out_dir=out, base_dir=base_dir, controller=args.controller,
                             fmu_cache=fmu_cache, network_cache=_cache(args), platforms=platforms, log=_say,
                             plant_fmu=Path(args.fmu) if args.fmu else None)
    for path in export.files.values():
        print(f"wrote {path}")
    print(f"{scenario.name}: {export.controller} over {export.t.size} holds of {export.step:g} s "
          f"(0 .. {export.stop_time:g} s); run system.ssp in an FMI 2.0 master, e.g. fmpy's SSP runner or libcosim "
          f"({export.files['readme']} says how)")
    return 0


def _table1(args) -> int:
    """Run the scenario files of Table 1's cases (train the Gaussian networks FC and NFC on
    the training curve, test every controller on the 2 cm circle) and print the errors
    beside the paper's; also Fig. 9's friction variants and a plant that differs from the
    nominal model. Writes JSON, a text report, and per case the scenario outputs (summary,
    CSV, plots, networks)."""
    from pycontrol.experiment.table1 import default_jobs, run_all

    if args.json is not None:
        _warn("pycontrol table1: warning: --json is deprecated, use --out")
        args.out = args.json
    args.json = args.out
    report = run_all(scenario_dir=args.scenarios, fmu=_fmu_path(args), cache=_cache(args), parts=tuple(args.parts.split(",")),
                     keys=tuple(args.cases.split(",")) if args.cases else None, variants=not args.no_variants,
                     log=_say, out=Path(args.json).parent,
                     jobs=args.jobs or default_jobs())
    written = report.write(args.json)
    print(report.text())
    for case in [*report.table1, *report.fig9, *([report.mismatch] if report.mismatch else [])]:
        for name, rounds in case.result.training.items():
            for line in _fit_lines(name, rounds, f"{case.key}: "):
                _warn(line)
    print(f"wrote {len(written)} files into {Path(args.json).parent}/ ({Path(args.json).name}, "
          f"{Path(args.json).stem}.txt, and per case its summary, CSV, plots and networks)")
    return 0


def _plan(args) -> int:
    """Design a training plan for identification: circles in the workspace region (a square
    of side SIZE around X, Y), each one lap at a fixed period, maximizing log det of the
    identification's scaled information matrix under the torque limits, the arm's reach and
    a tool speed limit (pycontrol.learning.excitation, CasADi and Ipopt). Writes the plan
    (TOML, the format of scenarios/data/region_plan.toml: a scenario names it with
    training.plan) and prints its identifiability next to the shipped region plan's."""
    from pycontrol.cache import atomic_write
    from pycontrol.experiment.designs import cached_design
    from pycontrol.experiment.plans import plan_figures, read_plan, shipped_region_plan
    from pycontrol.experiment.scenario import Limits
    from pycontrol.learning import excitation
    from pycontrol.model.dynamics import NominalModel, default_parameters

    def numbers(option: str, text: str, count: int) -> tuple[float, ...]:
        try:
            values = tuple(float(v) for v in text.split(","))
        except ValueError:
            values = ()
        if len(values) != count:
            raise excitation.DesignError(f"{option} {text!r}: expected {count} comma-separated numbers")
        return values

    tau_max = numbers("--tau-max", args.tau_max, 2)
    options = excitation.DesignOptions(region=numbers("--region", args.region, 3),  # type: ignore[arg-type]
                                       motions=args.motions, seed=args.seed, reach_beyond=args.reach_beyond,
                                       tau_max=tau_max,  # type: ignore[arg-type]
                                       speed_max=args.speed, duration=args.duration, starts=args.starts,
                                       noise=args.noise)
    if args.nominal is None:
        model = NominalModel(sign_smoothing=default_parameters()["v_fric"])  # the plant's Coulomb sign, as scenarios
    else:  # the model the torque limits are checked with: a scenario's own
        from pycontrol.experiment.builders import controller_model

        model = controller_model(_load_one(args.nominal, None)[1], default_parameters())
    cache = _cache(args)
    result = cached_design(options, model, cache=cache, log=_say) if cache is not None else \
        excitation.design(model, options, log=_say)
    shipped_file = shipped_region_plan()
    limits = Limits(tau_max=list(tau_max), v_s=args.speed)
    shipped = plan_figures(read_plan(shipped_file), base_dir=shipped_file.parent, model=model, limits=limits,
                           rate=options.rate, noise=options.noise)
    out = Path(args.out)
    text = excitation.plan_toml(result, comparison=[f"The shipped region plan ({shipped_file.name}): {shipped.line()}."])
    atomic_write(out, text.encode())
    designed = plan_figures(read_plan(out), base_dir=out.parent, model=model, limits=limits,
                            rate=options.rate, noise=options.noise)
    print(f"designed {len(result.motions)} circles in {result.seconds:.1f} s ({len(result.starts)} starts), "
          f"{sum(m.period for m in result.motions):.4g} s of teaching, {result.beyond * 1000:.1f} mm beyond the "
          f"region (reach_beyond {options.reach_beyond * 1000:g} mm) -> {out}")
    print(f"identifiability at {options.rate:g} Hz over the {len(excitation.determinable_directions(model).T)} "
          f"determinable directions (noise {options.noise:g}):")
    print(f"  {'plan':24s} {'log det':>9s} {'condition':>10s}  coefficients determined")
    for name, fig in (("designed", designed), (f"shipped {shipped_file.stem}", shipped)):
        print(f"  {name:24s} {fig.logdet:9.4g} {fig.condition:10.4g}  {len(fig.coefficients)} of {fig.total}")
    return 0


def _info(args) -> int:
    """What PATH is and what is in it. An FMU: its variables, parameters with units and
    bounds, and platforms (its binaries/ folders). A scenario file or shipped name: its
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
    fmu = _fmu_path(args) if kind == "scenario" else None  # what a scenario's [plant] is checked against
    print(describe.text(args.path, overrides=_overrides(args), fmu=fmu))
    return 0


def _simulate(args) -> int:
    """Simulate an FMU with fmpy (fmpy.simulate_fmu, the options of `fmpy simulate`): an
    input CSV (fmpy's format: a "time" column, then inputs by name), start values (--set
    NAME=VALUE, FMU variables here), the stop time, and the result written as CSV (fmpy's
    write_csv) or printed. The default FMU is the plant of the shipped Modelica source."""
    from pycontrol.plant.fmpy_run import simulate_fmu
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
                              solver=args.solver, output=args.output_variables, fmi_type=args.interface)
    except ContourError:
        raise
    except Exception as exc:  # fmpy's refusals (an unknown variable, a bad CSV) are bad input
        raise ContourError(f"{fmu}: {type(exc).__name__}: {exc}") from None
    if args.output:
        result.write_csv(args.output)
        _say(f"wrote {len(result.array)} rows of {', '.join(result.names)} to {args.output}")
    else:
        from io import StringIO

        buffer = StringIO()
        result.write_csv(buffer)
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


def _codes_of(name: str) -> list[str]:
    """The lines of :data:`EXIT_CODES` about command ``name``."""
    lines = EXIT_CODES.splitlines()
    for i, line in enumerate(lines):
        if line.startswith(f"  {name} "):
            return [line[len(name) + 2:], *_continuation(lines, i)]
    return []


def _continuation(lines: list[str], i: int) -> list[str]:
    out = []
    for more in lines[i + 1:]:
        if not more.startswith("   "):
            break
        out.append(more)
    return out


def _command(sub, name: str, run, *, help: str) -> argparse.ArgumentParser:
    """The parser of sub-command ``name``, which calls ``run(args)``; its description is
    ``run``'s docstring (white space folded: the help re-wraps it anyway)."""
    codes = " ".join(" ".join(_codes_of(name)).split())
    p = sub.add_parser(name, help=help, description=" ".join(run.__doc__.split()) if run.__doc__ else None,
                       epilog=f"exit codes: {codes}" if codes else None)
    p.set_defaults(run=run)
    return p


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


#: The exit codes of every command (the help's epilog; a test checks each command is
#: listed). The scheme: 0 ok; 1 the work ran but a controller (or a check) failed;
#: 2 bad input or a refused call, with a message and no traceback.
EXIT_CODES = """\
exit codes (every command: 0 ok; 1 a controller or check failed, the rest ran; 2 bad input
or a refused call, with a message and no traceback):
  build-fmu    0 built or up to date; 2 error
  check-plant  0 every interface within tolerance; 1 a check failed; 2 error
  scenarios    0
  info         0 described; 2 a path that is none of an FMU, scenario, artifact or cache
  simulate     0 simulated and written; 2 error (a bad input CSV, an unknown variable, ...)
  validate     0 every file valid (warnings and notes, on stderr, do not change it); 2 a problem
               in any file, a forecast saturation included unless limits.saturation = "warn"
  run          0 every controller ran; 1 a controller failed (its line says FAILED, the others ran);
               2 an invalid scenario (nothing is run). A controller whose torque reached the plant's
               limit still ran: its line says SATURATED (joint j), summary.json has saturated: true
               and the plots label it; exit 0, since the baselines (MTD, taught) saturate at sharp
               corners by design. A fit that did not converge is a warning on stderr
  train        0 trained (a fit that did not converge: a warning on stderr); 2 error
  identify     0 written; 2 error
  sweep        0 every point ran; 1 a point or controller failed (sweep.csv's status; saturated
               ones are its saturated column); 2 an invalid sweep; 130 interrupted
  export       0 written; 2 an invalid scenario or a controller that cannot be exported
  plan         0 written; 2 error (e.g. no design within the limits)
  table1       0 written (a fit that did not converge: a warning on stderr); 2 error
  cache        0 listed, cleared, or every entry verified; 1 verify found a bad entry (each is
               named by kind/key); 2 error
"""


#: The commands that start worker processes: ``--cache`` reaches those through
#: ``$PYCONTROL_CACHE`` too (in this process it is passed: :func:`pycontrol.cache.using`).
PROCESS_COMMANDS = ("sweep", "table1")


def _version() -> str:
    from pycontrol import __version__

    return __version__


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pycontrol",
        description="High-precision contour control of a two-link servo arm "
                    "(Zhang & Nakamura): plant FMU, realizable trajectories, Gaussian network feedforward.",
        epilog=EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"pycontrol {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = _command(sub, "build-fmu", _build_fmu, help="build the plant FMU from the Modelica source")
    _out_option(p, "fmus/ServoArm.fmu", metavar="FILE", what="FMU path to write")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=3,
                   help="FMI version of the archive: 3 (default) or 2; one archive holds one version")
    _platforms_option(p)
    _cache_options(p)

    p = _command(sub, "check-plant", _check_plant, help="compare the FMU (ME and CS) with the reference simulation")
    _fmu_options(p)
    p.add_argument("--duration", type=float, default=2.0, help="simulated time [s] (default: %(default)s)")

    _command(sub, "scenarios", _scenarios, help="list the shipped scenarios")

    p = _command(sub, "info", _info, help="describe an FMU, a scenario, a saved network or model, or the cache")
    p.add_argument("path", nargs="?", metavar="PATH",
                   help="an FMU, a scenario file or shipped name, an artifact file (.json), or a cache folder")
    _add(p, "--set")
    _add(p, "--fmu")
    _add(p, "--cache", nargs="?", const="",
         help="describe the cache: DIR, or without a value the default one ($PYCONTROL_CACHE, else "
              "~/.cache/pycontrol)")
    _add(p, "--no-cache")

    p = _command(sub, "simulate", _simulate, help="simulate an FMU with fmpy: input CSV, start values, output CSV")
    p.add_argument("fmu_file", nargs="?", metavar="FMU", help="the FMU (default: the plant of the shipped source)")
    p.add_argument("--input", default=None, metavar="CSV",
                   help="input signals: a CSV with a \"time\" column, then inputs by name (fmpy's format)")
    _add(p, "--set", help="start value of an FMU variable (a parameter, a start state); repeatable")
    p.add_argument("--start-time", type=float, default=None, metavar="T",
                   help="start time [s] (default: the FMU's default experiment, else 0)")
    p.add_argument("--stop-time", type=float, default=None, metavar="T",
                   help="stop time [s] (default: the FMU's default experiment)")
    p.add_argument("--step-size", type=float, default=None, metavar="H",
                   help="communication step of Co-Simulation, step of the Euler solver [s] (default: fmpy's)")
    p.add_argument("--output-interval", type=float, default=None, metavar="H",
                   help="interval of the output rows [s] (default: fmpy's)")
    p.add_argument("--relative-tolerance", type=float, default=None, metavar="TOL",
                   help="relative tolerance of CVode (default: the FMU's default experiment)")
    p.add_argument("--solver", choices=("CVode", "Euler"), default="CVode",
                   help="Model Exchange solver (default: %(default)s)")
    p.add_argument("--interface", choices=("ModelExchange", "CoSimulation"), default=None,
                   help="the FMU interface (default: fmpy's choice)")
    p.add_argument("--output-variables", nargs="+", default=None, metavar="NAME",
                   help="variables to record (default: the outputs)")
    p.add_argument("--output", default=None, metavar="CSV", help="result CSV to write (default: print it)")
    _cache_options(p)

    p = _command(sub, "validate", _validate, help="check scenario files; every problem is reported")
    _scenario_argument(p, many=True)
    _fmu_options(p)

    p = _command(sub, "run", _run, help="run scenarios: metrics, CSV and plots per scenario")
    _scenario_argument(p, many=True)
    _out_option(p, "results", what="output folder: DIR/<scenario>/ per scenario")
    _fmu_options(p)

    p = _command(sub, "train", _train, help="train a scenario's networks and save them")
    _scenario_argument(p)
    _out_option(p, "results/SCENARIO/networks")
    _fmu_options(p)

    p = _command(sub, "identify", _identify, help="identify the arm's physical parameters from a scenario or a log")
    p.add_argument("source", metavar="SCENARIO|LOG", help="scenario TOML file, shipped scenario name, or CSV log")
    _add(p, "--set")
    _out_option(p, "results/SOURCE/identified.json", metavar="FILE", what="identified model to write (JSON)")
    p.add_argument("--nominal", default=None, metavar="SCENARIO",
                   help="with a log: the scenario whose nominal model is the start (default: the Modelica defaults)")
    p.add_argument("--tau-max", default=None, metavar="A,B",
                   help="with a log: the torque limits [N.m] that mark saturated samples (needs torque columns)")
    _fmu_options(p)

    p = _command(sub, "sweep", _sweep, help="run a sweep file's points on Dask: sweep.csv, plots, per-point outputs")
    p.add_argument("file", metavar="SWEEP", help="sweep TOML file or shipped name (e.g. sweep_friction)")
    _add(p, "--set")
    _out_option(p, "results/SWEEP")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing Dask scheduler (tcp://HOST:PORT; tls:// with the TLS settings of the Dask "
                        "configuration, DASK_DISTRIBUTED__COMM__TLS__...: docs/clusters.md); default: a local cluster")
    _add(p, "--jobs")
    p.add_argument("--workers", type=_positive_int, default=None, metavar="N", help="deprecated: use --jobs")
    p.add_argument("--resume", action="store_true",
                   help="keep the points DIR holds that were made from the same inputs, compute the others")
    _fmu_options(p)

    p = _command(sub, "export", _export, help="a scenario's controller and plant as FMUs and an SSP system")
    _scenario_argument(p)
    _out_option(p, "results/SCENARIO/export")
    p.add_argument("--controller", default="gnn", metavar="NAME",
                   help="controller to export, any registry name (default: %(default)s, the project's default; "
                        "`pycontrol run` compares them)")
    _platforms_option(p)
    _fmu_options(p)

    p = _command(sub, "plan", _plan, help="design a training plan for identification (circles in a region)")
    p.add_argument("--region", required=True, metavar="X,Y,SIZE",
                   help="the workspace region [m]: a square of side SIZE around (X, Y)")
    p.add_argument("--motions", type=_positive_int, default=4, metavar="N", help="circles (default: %(default)s)")
    p.add_argument("--tau-max", default="2.0,1.0", metavar="A,B",
                   help="motor torque limits [N.m] (default: %(default)s, the scenarios' limits.tau_max)")
    p.add_argument("--speed", type=float, default=0.2, metavar="V",
                   help="tool speed limit [m/s] (default: %(default)s, the scenarios' limits.v_s)")
    p.add_argument("--reach-beyond", type=float, default=0.03, metavar="M",
                   help="how far the circles may leave the region [m] (default: %(default)s)")
    p.add_argument("--duration", type=float, default=30.0, metavar="S",
                   help="teaching time of the plan, the sum of the periods at most [s] (default: %(default)s)")
    p.add_argument("--starts", type=_positive_int, default=4, metavar="N",
                   help="random starts of the optimization (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the random starts (default: %(default)s)")
    p.add_argument("--noise", type=float, default=1e-3, metavar="SIGMA",
                   help="assumed RMS of the identification's weighted command residual, for the counts of determined "
                        "coefficients (default: %(default)s)")
    p.add_argument("--nominal", default=None, metavar="SCENARIO",
                   help="design with this scenario's nominal model (default: the Modelica defaults)")
    _out_option(p, "results/plan.toml", metavar="FILE", what="training plan file to write (TOML)")
    _cache_options(p)

    p = _command(sub, "table1", _table1,
                 help="the paper's Table 1 (and Fig. 9, and a mismatched plant): GNN vs baselines")
    _out_option(p, "results/table1/table1.json", metavar="FILE",
                what="JSON file to write (other outputs go beside it)")
    p.add_argument("--json", default=None, metavar="PATH", help="deprecated: use --out")
    _fmu_options(p)
    p.add_argument("--parts", default="table1,fig9,mismatch",
                   help="comma-separated parts to run: table1, fig9, mismatch (default: all)")
    p.add_argument("--cases", default=None,
                   help="comma-separated case keys to run within the parts (case1 case2 case3 fig9_mixed "
                        "fig9_coulomb fig9_viscous mismatch; default: all)")
    p.add_argument("--scenarios", default=None, metavar="DIR",
                   help="folder of the case scenario files (default: the shipped scenarios)")
    p.add_argument("--no-variants", action="store_true", help="skip the variants beyond the paper")
    _add(p, "--jobs")

    p = _command(sub, "cache", _cache_command, help="list, clear or verify the cache's entries")
    p.add_argument("action", choices=("list", "clear", "verify"), help="what to do")
    p.add_argument("--kind", default=None, metavar="KIND",
                   help="only the entries of this kind (fmus, kernels, networks, ...; default: all)")
    p.add_argument("--remove", action="store_true", help="with verify: remove the entries that fail")
    _add(p, "--cache")

    for p in sub.choices.values():  # every command
        _add(p, "--quiet")
        _add(p, "--verbose")
    return parser


def markdown() -> str:
    """The tables of docs/cli.md: every command with its options, and the shared options
    with their defaults (a test keeps the page in sync with the parser)."""
    parser = _parser()
    commands: dict[str, argparse.ArgumentParser] = parser._subparsers._group_actions[0].choices  # type: ignore
    helps = {a.dest: a.help for a in parser._subparsers._group_actions[0]._choices_actions}  # type: ignore[union-attr]

    def flags(p) -> list[str]:
        return [a.option_strings[-1] for a in p._actions if a.option_strings and a.option_strings[-1] != "--help"]

    lines = ["| command | what it does | `--out` default | options (shared ones in the second table) |",
             "|---|---|---|---|"]
    for name, p in commands.items():
        positional = " ".join(str(a.metavar or a.dest) for a in p._actions if not a.option_strings)
        options = ", ".join(f"`{f}`" for f in flags(p))
        out = next((a.help for a in p._actions if "--out" in a.option_strings), None)
        out_default = f"`{out.rsplit('(default: ', 1)[1].rstrip(')')}`" if out else ""
        what = f"{helps.get(name, '')}{f' ({positional})' if positional else ''}".replace("|", "\\|")
        lines.append(f"| `{name}` | {what} | {out_default} | {options} |")
    lines += ["", "| shared option | default | meaning |", "|---|---|---|"]
    for flag, spec in SHARED_OPTIONS.items():
        default = "off" if spec.get("action") == "store_true" else "none" if spec.get("default") is None else \
            spec["default"]
        short = {"--quiet": "`-q`, ", "--verbose": "`-v`, "}.get(flag, "")
        lines.append(f"| `{flag}` | {default} | {short}{spec['help']} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pycontrol`` console script; returns the exit code."""
    import os

    global _verbosity

    args = _parser().parse_args(argv)
    if args.quiet and args.verbose:
        print(f"pycontrol {args.command}: error: --quiet and --verbose together", file=sys.stderr)
        return 2
    _verbosity = 0 if args.quiet else 2 if args.verbose else 1
    from pycontrol.cache import Cache, using

    before = os.environ.get("PYCONTROL_CACHE")
    folder = getattr(args, "cache", None)
    if folder and args.command in PROCESS_COMMANDS:  # their worker processes find it so
        os.environ["PYCONTROL_CACHE"] = str(Path(folder).expanduser())
    try:
        with using(Cache(folder) if folder else None):  # the compiled kernels follow --cache
            return args.run(args)
    except ContourError as exc:
        print(f"pycontrol {args.command}: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if before is None:
            os.environ.pop("PYCONTROL_CACHE", None)
        else:
            os.environ["PYCONTROL_CACHE"] = before


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
