"""The commands on scenarios and what is made from them: ``scenarios``, ``validate``,
``run``, ``train``, ``identify``, ``sweep``, ``export``, ``table1``, ``plan``. Each is
``_<command>(args) -> int`` (the exit code); its docstring is the command's ``--help``
description; the library is imported inside, so ``--help`` stays instant."""

from __future__ import annotations

import sys
from pathlib import Path

from pycontrol.cli import options
from pycontrol.cli.options import (_cache, _detail, _fmu_given, _fmu_path, _folder_name, _load_all, _load_one,
                                   _overrides, _plant_fmu, _progress, _say, _warn)
from pycontrol.errors import ContourError

def _validate(args) -> int:
    """Load and validate scenario files (paths or shipped names) without running them,
    against the plant FMU's declared parameters. Exit 2 if any is invalid."""
    from pycontrol.experiment.overrides import load_sweep
    from pycontrol.experiment.scenario import ScenarioError, read_toml

    fmu_path, overrides = _fmu_given(args), _overrides(args)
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


def _run(args) -> int:
    """Run each scenario (all are validated first) and write DIR/<scenario>/summary.json,
    one CSV per controller, PNG plots (--plots) and index.html. Trained networks are cached
    by content and reused. Exit 1 if a controller failed (its error is in summary.json; the
    others ran)."""
    from pycontrol.experiment.runner import run_scenario, saturation_note

    scenarios, problems = _load_all(args.files, _fmu_given(args), _overrides(args))  # all validated before any runs
    if problems:
        print("\n".join(problems), file=sys.stderr)
        return 2
    out, cache = Path(args.out), _cache(args)
    failed, fits = False, {}
    steps = sum(len(sc.controllers.compare) for _, sc, _ in scenarios)
    with _progress(steps, "scenarios") as bar:
        def log(message: str) -> None:
            _detail(message)
            bar.set_postfix_str(message[:40])
            if message.startswith("running"):
                bar.update(1)

        for base_dir, scenario, _ in scenarios:
            result = run_scenario(scenario, base_dir=base_dir, fmu=_fmu_given(args), cache=cache, log=log,
                                  plant_cache=cache)
            result.write(out / scenario.name, plots=args.plots)
            print(_run_line(result, out / scenario.name))
            note = saturation_note(scenario, result.controllers)
            if note:
                _say(f"{scenario.name}: note: {note}")
            for name, rounds in result.training.items():
                decided = _decisions(rounds)
                if decided:
                    _say(f"{scenario.name}: {name}: {decided}")
            fits.update({f"{scenario.name}: {name}": rounds for name, rounds in result.training.items()})
            failed |= not all(r.ok for r in result.controllers.values())
    _warn_fits(fits)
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


def _warn_fits(fits: dict) -> None:
    """Say on stderr which of a command's network fits did not converge: every one in
    full with ``--verbose``; else one line that counts them and names where they are.

    Parameters
    ----------
    fits : dict
        A fit's place (``"case1: gnn_fc"``) to its rounds of fit summaries (as
        ``summary.json``'s ``training`` lists them).
    """
    from pycontrol.learning.training import unconverged

    stopped = [place for place, rounds in fits.items() if unconverged(rounds)]
    if not stopped:
        return
    if options._verbosity >= 2:
        for place in stopped:
            where, _, name = place.rpartition(": ")
            for line in _fit_lines(name, fits[place], f"{where}: " if where else ""):
                _warn(line)
        return
    _warn(f"warning: {len(stopped)} of {len(fits)} network fits stopped before converging ({', '.join(stopped)}): "
          "each network is where its fit stopped, not a minimum of its loss; -v or summary.json's training for "
          "details")


def _decisions(rounds) -> str | None:
    """What the held-out decisions of a gated controller (``gnn``) kept, in one line, from
    its last round's training record (None for a controller without such decisions)."""
    record = (rounds or [{}])[-1]
    identification, correction = record.get("identification"), record.get("correction")
    if not isinstance(correction, dict):
        return None
    parts = []
    if isinstance(identification, dict):
        error = identification.get("held_out_error") or {}
        if identification.get("chosen"):
            estimated = len(identification.get("base", []))
            part = f"identified ({estimated} of {estimated + len(identification.get('held', {}))} parameters estimated"
        else:
            part = "nominal parameters (identification not kept" + (
                f": {identification['reason']}" if identification.get("reason") else "")
        if error.get("identified") is not None and error.get("nominal") is not None:
            part += f"; held-out {error['identified']:.3g} against {error['nominal']:.3g} for the nominal model"
        parts.append(part + ")")
    error = correction.get("held_out_error") or {}
    part = "local correction kept" if correction.get("chosen") else "no local correction"
    if error.get("corrected") is not None and error.get("model") is not None:
        part += f" (held-out {error['corrected']:.3g} against {error['model']:.3g} without it)"
    parts.append(part)
    return "; ".join(parts)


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

    try:
        base_dir, scenario = _load_one(args.file, _fmu_given(args), _overrides(args))
        fmu_path = _plant_fmu(args, scenario)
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
        fits = {}
        for name in names:
            network, fits[name], cached = session.network(name)
            path = network.save(out / f"{name}.json")
            print(f"{name}: {path}" + (" (from the cache)" if cached else ""))
    _warn_fits(fits)
    return 0


def _identify(args) -> int:
    """Identify the arm's physical parameters and write them as FILE (JSON: values, standard
    errors, the parameters held at their nominal values and why, the digest of the data).
    From a scenario: the teaching patterns of its training motions on the plant (cached
    like a training). From CSV logs of one arm (time, commands, joint angles; see
    docs/logs.md): one parameter set for all logs, by output error (the model simulated
    under the logged commands, fitted to the measured angles) from the equation-error
    start; the model starts from the Modelica defaults or from --nominal SCENARIO's
    nominal model. The summary says the noise level and the residual against it."""
    sources = [Path(s) for s in args.source]
    name = args.source[0]
    try:
        logs = [s for s in sources if s.suffix.lower() == ".csv"]
        if logs and len(logs) != len(sources):
            raise ContourError("give one scenario or CSV logs, not both")
        if not logs and len(sources) > 1:
            raise ContourError(f"one scenario at a time, got {len(sources)}")
        if logs:
            result = _identify_logs(args, logs)
        else:
            from pycontrol.experiment.runner import Session
            from pycontrol.plant import Fmu

            if args.column or args.units:
                raise ContourError("--column and --units are for logs (a scenario names them in training.log_columns "
                                   "and training.log_units)")
            base_dir, scenario = _load_one(name, _fmu_given(args), _overrides(args))
            if scenario.training is None:
                raise ContourError(f"{name}: training: missing: identification drives the training motions")
            fmu_path = _plant_fmu(args, scenario)
            with Fmu(fmu_path) as fmu:
                session = Session(scenario, base_dir=base_dir, fmu=fmu, cache=_cache(args), log=_say)
                result, _, cached = session.network("identified")
    except ContourError as exc:
        print(exc if str(exc).startswith(name) else f"{name}: {exc}", file=sys.stderr)
        return 2
    print("\n".join(result.report()))
    decision = result.metadata.get("decision")
    if decision is not None and not decision["chosen"]:
        print("the identified parameters predict the held-out training motion no better than the nominal ones: "
              "the file keeps the nominal values")
    out = args.out if args.out is not None else Path("results") / Path(name).stem / "identified.json"
    print(f"wrote {result.save(out)}")
    return 0


def _pairs(values: list[str], option: str) -> dict[str, str]:
    """``["a=b", ...]`` -> ``{"a": "b"}``; a value without ``=`` is an error naming the option."""
    out = {}
    for value in values:
        key, sep, rest = value.partition("=")
        if not sep or not key.strip() or not rest.strip():
            raise ContourError(f"{option} {value!r}: expected NAME=VALUE")
        out[key.strip()] = rest.strip()
    return out


def _identify_logs(args, paths: list[Path]):
    """The identification from CSV logs (see :func:`_identify`)."""
    from pycontrol.learning.logs import read_logs
    from pycontrol.learning.output_error import identify_logs

    model, tau = _log_model(args)
    if args.tau_max is not None:
        tau = tuple(float(v) for v in args.tau_max.split(","))
    samples = read_logs(paths, columns=_pairs(args.column, "--column"), units=_pairs(args.units, "--units"))
    _say(f"identify: {len(samples)} log(s), {sum(len(s) for s in samples)} samples; torque limits "
         f"{tau[0]:g}, {tau[1]:g} N.m; {args.identification.replace('_', ' ')}")
    return identify_logs(model, samples, tau_max=tau, method=args.identification,
                         metadata={"logs": [str(p) for p in paths]})


def _log_model(args):
    """(the start model, the torque limits (2,) [N.m]) of an identification from logs."""
    from pycontrol.experiment.builders import log_start

    return log_start(None if args.nominal is None else _load_one(args.nominal, None)[1])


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
    try:
        spec = load_sweep(args.file, fmu=_fmu_given(args), overrides=_overrides(args))
        fmu_path = _plant_fmu(args, spec.points[0].scenario)  # the points share the file's [plant] package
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
                           log=None if sys.stderr.isatty() or options._verbosity == 0 else _say)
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
    from pycontrol.export.system import FILES, export_scenario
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
    scenarios, problems = _load_all([args.file], _fmu_given(args), _overrides(args))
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
    for role, why in export.left_out.items():
        print(f"left out {FILES[role]}: {why}")
    what = (f"run system.ssp in an FMI 2.0 master, e.g. fmpy's SSP runner or libcosim ({export.files['readme']} "
            "says how)") if "system" in export.files else f"no system.ssp ({export.files['readme']} says why)"
    print(f"{scenario.name}: {export.controller} over {export.t.size} holds of {export.step:g} s "
          f"(0 .. {export.stop_time:g} s); {what}")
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
    if options._verbosity != 1:  # (normally each case's progress line names its fits that stopped early)
        _warn_fits({f"{case.key}: {name}": rounds
                    for case in [*report.table1, *report.fig9, *([report.mismatch] if report.mismatch else [])]
                    for name, rounds in case.result.training.items()})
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

