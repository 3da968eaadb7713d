"""Learning off the training curve: the shipped mismatch set, per scenario.

For every shipped mismatch scenario (``scenarios/mismatch*.toml``: plants the nominal
model gets wrong, on contours inside and outside the trained region) prints the Cartesian
E_rms [mm] of the nominal inverse, the paper's GNN-FC, ``identified`` (the nominal inverse
with the identified parameters), the default ``gnn`` (that model plus the gated local
correction) and ILC after k trials on the test motion itself, with ``gnn``'s coverage of
the test motion, its gain over the nominal inverse and whether it keeps within
``1.05 x nominal + 1e-4 mm``. Then the costs: the identification's time for 10,000
teaching patterns, a plan design's time (``pycontrol plan``'s default settings), and a
``gnn`` run's time relative to the nominal inverse's (the largest over the set). Last line::

    learning: worst_vs_nominal=<r> median_gain_in_coverage=<g> off_coverage_gain_min=<o>

``worst_vs_nominal``: the largest ``gnn / nominal`` over the set (<= 1.05 the goal);
``median_gain_in_coverage``: the median ``nominal / gnn`` over the scenarios whose test
motion is at least :data:`IN_COVERAGE` inside gnn's training envelope (>= 300 the goal);
``off_coverage_gain_min``: the smallest ``nominal / gnn`` over the others (>= 30 the goal).

    python bench/learning.py [--no-paper] [--trials 5] [--cache DIR] [--figure PNG]

It also draws ``mismatch.toml``'s identification (the identified parameters with their
error bars beside the nominal and the plant values) into ``--figure`` (default
``docs/identified_parameters.png``; none with ``--quick``).

Then the plants the model does not describe (``scenarios/unmodeled/``: Modelica variants of
the arm with a torque ripple, position-dependent friction or a tilted base, with and
without mismatch plant A's parameter errors; a contour inside the region plan and one far
outside): ``gnn`` against its base, the identified model, and against the floor, with the
identification's coefficient error with and without the effect::

    unmodeled_inside_gain_min=<g> unmodeled_far_worst=<w>

(on the last line: the smallest ``identified / gnn`` inside, >= 20 the goal; the largest
``gnn / identified`` far outside, <= 1.02 the goal).

Then re-teaching on the job: ``--reteach`` (default ``mismatch_c_pentagon``) with the test
motion added to its training plan (``training.motions``, ``test_motion = true``), after 1,
2 and 3 collect/refit rounds, beside ILC after as many trials: what each gets from
repeating the task itself.

Networks are cached (``$PYCONTROL_CACHE`` or ``--cache``): a second run only drives the
plant. ``--no-paper`` skips GNN-FC (its fit is the slow part).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import _record  # noqa: E402

#: A test motion counts as inside gnn's coverage when at least this fraction is inside.
IN_COVERAGE = 0.9
#: gnn's bound against the nominal inverse (issue: never worse than the model).
BOUND_FACTOR, BOUND_MM = 1.05, 1e-4


def main() -> None:
    from pycontrol.cache import Cache
    from pycontrol.experiment.runner import run_scenario
    from pycontrol.experiment.scenario import load
    from pycontrol.plant import Fmu
    from pycontrol.resources import shipped_scenarios

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--no-paper", action="store_true", help="skip GNN-FC")
    parser.add_argument("--trials", type=int, default=5, help="ILC trials (default %(default)s)")
    parser.add_argument("--cache", default=None, help="cache folder")
    parser.add_argument("--reteach", default="mismatch_c_pentagon", help="scenario re-taught on its own motion")
    parser.add_argument("--quick", action="store_true", help="a smoke run: mismatch.toml only (the paper's single "
                        "training curve), no GNN-FC, 1 ILC trial, no re-teaching, a small one-start design")
    parser.add_argument("--figure", default=str(ROOT / "docs" / "identified_parameters.png"),
                        help="where to draw mismatch.toml's identification (default: %(default)s)")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = parser.parse_args()
    if args.quick:
        args.no_paper, args.trials, args.reteach = True, 1, ""
    compare = ["nominal", *([] if args.no_paper else ["gnn_fc"]), "identified", "gnn", "ilc"]
    names = [n for n in shipped_scenarios() if n.startswith("mismatch")]
    if args.quick:
        names = ["mismatch"]
    rows = {}
    print(f"{'scenario':22s}{'nominal':>10s}{'GNN-FC':>10s}{'identified':>11s}{'gnn':>10s}"
          f"{'ILC k=' + str(args.trials):>10s}{'floor':>10s}{'gain':>10s}{'inside':>8s}{'bound':>7s}{'s':>6s}   "
          "(Cartesian E_rms [mm])")
    ratios, gains, off, costs, floor_ratios, floors, loaded = [], [], [], [], [], {}, {}
    with Fmu() as fmu:
        for name in names:
            scenario = loaded[name] = load(name, fmu=fmu)
            controllers = scenario.controllers.model_copy(update={"compare": compare, "ilc_trials": args.trials})
            scenario = scenario.model_copy(update={"controllers": controllers})
            began = time.perf_counter()
            result = run_scenario(scenario, base_dir=shipped_scenarios()[name].parent, fmu=fmu,
                                  cache=Cache(args.cache))
            e = {n: result.e_rms_cart_mm(n) for n in compare}
            floors[name] = floor_mm(result, scenario, fmu)
            coverage = result.controllers["gnn"].coverage.inside
            floor_ratios.append(e["gnn"] / floors[name])
            ratios.append(e["gnn"] / e["nominal"])
            ok = e["gnn"] <= BOUND_FACTOR * e["nominal"] + BOUND_MM
            (gains if coverage >= IN_COVERAGE else off).append(e["nominal"] / e["gnn"])
            costs.append(result.seconds["run gnn"] / result.seconds["run nominal"])
            fc = "" if args.no_paper else f"{e['gnn_fc']:10.3g}"
            rows[name] = {"e_rms_cart_mm": e, "floor_mm": floors[name], "inside": coverage, "bound_ok": ok,
                          "gnn_cost_vs_nominal": costs[-1]}
            if name == "mismatch" and args.figure and not args.quick:
                figure(result, scenario, args.figure)
            print(f"{name:22s}{e['nominal']:10.3g}{fc:>10s}{e['identified']:11.3g}{e['gnn']:10.3g}{e['ilc']:10.3g}"
                  f"{floors[name]:10.3g}{e['nominal'] / e['gnn']:10.3g}{100 * coverage:7.0f}%{'ok' if ok else 'NO':>7s}"
                  f"{time.perf_counter() - began:6.0f}")
    print(f"(floor: the nominal inverse given the plant's true parameters; gain: nominal / gnn; inside: gnn's "
          f"coverage of the test motion; bound: gnn <= {BOUND_FACTOR:g} x nominal + {BOUND_MM:g} mm; in coverage: "
          f"inside >= {100 * IN_COVERAGE:.0f} %)")
    print(f"teaching data driven on the plant FMU: floor_ratio_max={max(floor_ratios):.3g} (gnn / floor, the "
          "largest over the set)")
    with Fmu() as fmu:
        from_logs = logs_section(names, loaded, floors, fmu=fmu, cache=Cache(args.cache), quick=args.quick,
                                 paper=not args.no_paper)
    unmodeled = unmodeled_section(cache=Cache(args.cache), quick=args.quick)
    if args.reteach:
        reteach(args.reteach, Cache(args.cache))
    identify_s = identification_seconds()
    timing = log_identification_seconds(quick=args.quick)
    what = f"one {QUICK_LOG_S:g} s log (quick)" if args.quick else "three 10 s logs"
    print(f"identification from {what} (output error): {timing['identify_logs_s']:.3g} s; from one "
          f"{timing['long_log_s']:.0f} s log ({timing['long_log_samples']} samples): {timing['identify_long_s']:.3g} s, "
          f"{timing['identify_long_rss_mb']:.0f} MB at most")
    design_s = design_seconds(quick=args.quick)
    settings = "one start, quick" if args.quick else "pycontrol plan defaults"
    print(f"identification of 10,000 patterns: {identify_s:.3g} s; plan design ({settings}): {design_s:.3g} s; "
          f"gnn run / nominal inverse run: {max(costs):.3g} at most")
    median = statistics.median(gains) if gains else float("nan")
    off_min = min(off) if off else float("nan")
    figures = from_logs["figures"]
    print(f"learning: worst_vs_nominal={max(ratios):.3g} median_gain_in_coverage={median:.3g} "
          f"off_coverage_gain_min={off_min:.3g} floor_ratio_max={max(floor_ratios):.3g} "
          f"logs_off_coverage_gain_min={_g(figures['logs_off_coverage_gain_min'])} "
          f"logs_floor_ratio_max={_g(figures['logs_floor_ratio_max'])} "
          f"identify_logs_s={timing['identify_logs_s']:.3g} identify_600k_s={_g(timing['identify_600k_s'])} "
          f"identify_600k_rss_mb={_g(timing['identify_600k_rss_mb'])} "
          f"unmodeled_inside_gain_min={_g(unmodeled['unmodeled_inside_gain_min'])} "
          f"unmodeled_far_worst={_g(unmodeled['unmodeled_far_worst'])}")
    written = _record.write("learning", {
            "scenarios": rows, "worst_vs_nominal": max(ratios),
            "median_gain_in_coverage": None if not gains else median,
            "off_coverage_gain_min": None if not off else off_min, "identify_s_10k": identify_s,
            "design_s": design_s, "gnn_cost_vs_nominal": max(costs), "floor_ratio_max": max(floor_ratios),
            "logs": from_logs, **figures, **timing, "unmodeled": unmodeled["scenarios"],
            **{k: v for k, v in unmodeled.items() if k != "scenarios"}}, path=args.json, quick=args.quick)
    if written:
        print(f"wrote {written}", file=sys.stderr)


def _g(value) -> str:
    return "n/a" if value is None else f"{value:.3g}"


def floor_mm(result, scenario, fmu) -> float:
    """Cartesian E_rms [mm] of the exact model's floor on ``result``'s trajectory: the
    nominal inverse given the plant's true parameters (``[plant]`` over the nominal ones)."""
    from pycontrol.control.controllers import NominalInverse
    from pycontrol.control.drive import drive
    from pycontrol.control.metrics import run_metrics
    from pycontrol.experiment import builders

    params = builders.plant_parameters(scenario)
    true = _true_model(scenario, fmu)
    sim = scenario.simulation
    run = drive(NominalInverse(true), result.trajectory, params=params, fmu=fmu, dt=sim.hold, hold=sim.hold_rule,
                interface=sim.interface)
    return run_metrics(run, tau_max=result.tau_max, path=result.trajectory.path).e_rms_cart_mm


#: The plants the model does not describe (scenarios/unmodeled/: a Modelica variant of the
#: arm with one effect the controllers' model lacks, with and without mismatch plant A's
#: parameter errors), each on a contour inside the region plan and one far outside.
UNMODELED = "unmodeled"
#: ``--quick``: the one unmodeled scenario run (a smoke run).
QUICK_UNMODELED = ("tilt_inside",)


def unmodeled_section(*, cache, quick: bool) -> dict:
    """gnn against its base (the identified model) and the exact model's floor on the
    unmodeled plants; the coefficients' error of the identification with the effect and,
    for plant A, without it (the shipped ``mismatch_a_circle``, same plan and parameters).

    Parameters
    ----------
    cache : pycontrol.cache.Cache
        Where the networks are.
    quick : bool
        Only :data:`QUICK_UNMODELED`.

    Returns
    -------
    dict
        Per scenario its errors [mm], and ``unmodeled_inside_gain_min`` (the smallest
        identified / gnn inside), ``unmodeled_far_worst`` (the largest gnn / identified far
        outside), ``unmodeled_mismatch_far_floor_ratio_max`` (the largest gnn / floor far
        outside on the plants with parameter errors).
    """
    from pycontrol.experiment import builders
    from pycontrol.experiment.runner import run_scenario
    from pycontrol.experiment.scenario import load
    from pycontrol.learning.identify import coefficients
    from pycontrol.plant import Fmu
    from pycontrol.resources import scenario_dir, shipped_scenarios

    folder = scenario_dir() / UNMODELED
    names = QUICK_UNMODELED if quick else sorted(p.stem for p in folder.glob("*.toml"))
    print(f"\nplants the model does not describe ({folder.relative_to(ROOT) if folder.is_relative_to(ROOT) else folder}; "
          "E_rms [mm]; base: the identified model)")
    print(f"{'scenario':28s}{'nominal':>10s}{'identified':>11s}{'gnn':>10s}{'floor':>10s}{'gnn/base':>10s}"
          f"{'gnn/floor':>10s}{'inside':>8s}{'coef err':>10s}")
    rows, inside_gains, far_ratios, far_floor = {}, [], [], []

    def coefficient_error(identified, true) -> float:
        """The largest relative error of the identified model's coefficients."""
        c_id, c_true = coefficients(identified), coefficients(true)
        return max(abs(c_id[k] - v) / abs(v) for k, v in c_true.items() if abs(v) > 0)

    for name in names:
        path = folder / f"{name}.toml"
        scenario = load(path)
        result = run_scenario(scenario, base_dir=folder, cache=cache)
        with Fmu(builders.plant_fmu(scenario, cache=cache)) as plant:
            floor = floor_mm(result, scenario, plant)
            true = _true_model(scenario, plant)
        e = {n: result.e_rms_cart_mm(n) for n in ("nominal", "identified", "gnn")}
        coverage = result.controllers["gnn"].coverage.inside
        error = coefficient_error(result.networks["identified"].model, true)
        ratio = e["gnn"] / e["identified"]
        if name.endswith("_inside"):
            inside_gains.append(1 / ratio)
        else:
            far_ratios.append(ratio)
            if "_mismatch_" in name:
                far_floor.append(e["gnn"] / floor)
        rows[name] = {"e_rms_cart_mm": e, "floor_mm": floor, "inside": coverage, "coefficient_error": error}
        print(f"{name:28s}{e['nominal']:10.3g}{e['identified']:11.3g}{e['gnn']:10.3g}{floor:10.3g}{ratio:10.3g}"
              f"{e['gnn'] / floor:10.3g}{100 * coverage:7.0f}%{error:10.2g}")
    without = None
    if not quick:  # plant A's identification on the same plan, without the effect
        name = "mismatch_a_circle"
        scenario = load(name)
        scenario = scenario.model_copy(update={"controllers": scenario.controllers.model_copy(
            update={"compare": ["nominal", "identified"]})})
        result = run_scenario(scenario, base_dir=shipped_scenarios()[name].parent, cache=cache)
        with Fmu(builders.plant_fmu(scenario, cache=cache)) as plant:
            without = coefficient_error(result.networks["identified"].model, _true_model(scenario, plant))
        print(f"plant A's coefficients without the unmodeled effect ({name}): largest relative error {without:.2g}")
    figures = {"unmodeled_inside_gain_min": min(inside_gains) if inside_gains else None,
               "unmodeled_far_worst": max(far_ratios) if far_ratios else None,
               "unmodeled_mismatch_far_floor_ratio_max": max(far_floor) if far_floor else None,
               "unmodeled_coefficient_error_without": without}
    print("(gnn/base: gnn over its base model, inside at most 1/20 the goal, far at most 1.02; gnn/floor: over the "
          "nominal inverse given the plant's true parameters, what the effect alone leaves, far at most 1.5 with "
          "parameter errors; coef err: the identification's largest relative coefficient error)")
    return {"scenarios": rows, **figures}


def _true_model(scenario, plant):
    """The controllers' model with the plant's true parameter values (those it has)."""
    from pycontrol.experiment import builders

    model = builders.controller_model(scenario, plant.parameters)
    params = builders.plant_parameters(scenario)
    return replace(model, parameters={**model.parameters, **{k: v for k, v in params.items() if k in model.parameters}})


#: The logs' noise [rad] (white, on angles rounded to 1e-6 rad encoder steps).
LOG_NOISE = 1e-6
#: The logs' motions are timed under this fraction of the torque limits (a log of an arm at
#: work, not at its limits: the minimum-time law's rectangle at the limits themselves
#: saturates on a plant with more friction than the model).
LOG_TORQUE = 0.7
#: ``--quick``: the length [s] of the log whose identification is timed (a smoke run).
QUICK_LOG_S = 3.0


def logs_section(names, loaded, floors, *, fmu, cache, quick: bool, paper: bool) -> dict:
    """The mismatch set trained from logs instead of teaching data: per plant, three logs
    (the region plan's training curve, circle and rounded rectangle, driven by the nominal
    inverse on the plant; angles on 1e-6 rad encoder steps plus :data:`LOG_NOISE` of white
    noise), ``training.log`` naming them, identified by output error and, for comparison,
    by equation error. Prints a table and returns its rows and figures."""
    import tempfile

    from pycontrol.experiment import builders
    from pycontrol.experiment.plans import plan_trajectories, read_plan
    from pycontrol.experiment.runner import run_scenario
    from pycontrol.experiment.scenario import Training
    from pycontrol.experiment.synthetic_logs import simulated_logs
    from pycontrol.resources import shipped_scenarios

    methods = ("output_error",) if quick else ("output_error", "equation_error")
    chosen = names
    print(f"\nfrom three logs per plant ({LOG_NOISE:g} rad noise on 1e-6 rad encoder steps; the region plan's "
          f"training curve, circle and rounded rectangle timed under {LOG_TORQUE:.0%} of the torque limits"
          f"{'; quick: a 3 s training curve and the circle' if quick else ''}): Cartesian E_rms [mm]")
    print(f"  {'scenario':22s}{'nominal':>10s}{'GNN-FC':>10s}{'gnn (OE)':>10s}{'gnn (EE)':>10s}{'floor':>10s}"
          f"{'gain':>10s}{'/floor':>10s}{'inside':>8s}")
    rows, made = {}, {}
    plan = read_plan(ROOT / "scenarios" / "data" / "region_plan.toml")
    plan = plan.model_copy(update={"motions": plan.motions[1:]})  # the training curve, circle, rectangle
    if quick:
        plan = plan.model_copy(update={"period": 3.0, "motions": plan.motions[:1]})
    with tempfile.TemporaryDirectory() as folder:
        for name in chosen:
            scenario = loaded[name]
            params = builders.plant_parameters(scenario)
            model = builders.controller_model(scenario, fmu.parameters)
            key = repr((sorted(params.items()), sorted(model.parameters.items())))
            if key not in made:  # one arm, one set of logs, for all its scenarios
                limits = scenario.limits.model_copy(update={"tau_max": [LOG_TORQUE * x for x in scenario.limits.tau_max]})
                motions = plan_trajectories(plan, base_dir=ROOT / "scenarios" / "data", model=model, limits=limits)
                made[key] = simulated_logs(Path(folder) / f"plant{len(made)}", motions, model=model, plant=params,
                                           fmu=fmu, noise=LOG_NOISE, seed=len(made))
            e, coverage = {}, None
            for method in methods:
                compare = ["nominal", "gnn", *(["gnn_fc"] if paper and method == "output_error" else [])]
                variant = scenario.model_copy(update={
                    "training": Training(log=[str(p) for p in made[key]], identification=method),
                    "controllers": scenario.controllers.model_copy(update={"compare": compare})})
                result = run_scenario(variant, base_dir=shipped_scenarios()[name].parent, fmu=fmu, cache=cache)
                e["nominal"] = result.e_rms_cart_mm("nominal")
                e[f"gnn_{method}"] = result.e_rms_cart_mm("gnn")
                if "gnn_fc" in compare:
                    e["gnn_fc"] = result.e_rms_cart_mm("gnn_fc")
                if method == "output_error":
                    coverage = result.controllers["gnn"].coverage.inside
            gnn = e["gnn_output_error"]
            rows[name] = {"e_rms_cart_mm": e, "floor_mm": floors[name], "inside": coverage}
            print(f"  {name:22s}{e['nominal']:10.3g}{_g(e.get('gnn_fc')):>10s}{gnn:10.3g}"
                  f"{_g(e.get('gnn_equation_error')):>10s}{floors[name]:10.3g}{e['nominal'] / gnn:10.3g}"
                  f"{gnn / floors[name]:10.3g}{100 * coverage:7.0f}%")
    far = [r for r in rows.values() if r["inside"] < IN_COVERAGE]
    near = [r for r in rows.values() if r["inside"] >= IN_COVERAGE]

    def figures(method: str) -> dict:
        gnn = f"gnn_{method}"
        return {"off_coverage_gain_min": min((r["e_rms_cart_mm"]["nominal"] / r["e_rms_cart_mm"][gnn] for r in far),
                                             default=None),
                "floor_ratio_max": max((r["e_rms_cart_mm"][gnn] / r["floor_mm"] for r in rows.values()),
                                       default=None)}
    oe = figures("output_error")
    out = {"logs_off_coverage_gain_min": oe["off_coverage_gain_min"], "logs_floor_ratio_max": oe["floor_ratio_max"]}
    if "equation_error" in methods:
        ee = figures("equation_error")
        out.update({"logs_ee_off_coverage_gain_min": ee["off_coverage_gain_min"],
                    "logs_ee_floor_ratio_max": ee["floor_ratio_max"]})
        print(f"  equation error for comparison: off_coverage_gain_min={_g(ee['off_coverage_gain_min'])} "
              f"floor_ratio_max={_g(ee['floor_ratio_max'])}")
    if paper:
        worse = [n for n, r in rows.items() if r["inside"] >= IN_COVERAGE
                 and r["e_rms_cart_mm"]["gnn_output_error"] > r["e_rms_cart_mm"]["gnn_fc"]]
        out["logs_in_coverage_beats_gnn_fc"] = not worse
        print(f"  inside the region gnn (OE) is at least as good as GNN-FC: {'yes' if not worse else 'no: ' + ', '.join(worse)}"
              f" ({len(near)} scenario(s))")
    print(f"  (gain: nominal / gnn (OE); /floor: gnn (OE) / floor; far: inside < {100 * IN_COVERAGE:.0f} %)")
    return {"scenarios": rows, "noise_rad": LOG_NOISE, "figures": out}


def log_identification_seconds(*, quick: bool) -> dict:
    """Wall times of output error from logs, its kernels compiled (a second call): three
    10 s logs of plant A (two training curves and a circle of the region), and one long
    log (a training curve driven for 600 s, 600,000 samples) in a process of its own, which
    measures its peak resident memory too. ``quick``: one log of ``QUICK_LOG_S`` (the first
    seconds of the training curve) as both, a smoke run."""
    import subprocess
    import tempfile

    from pycontrol.experiment.synthetic_logs import simulated_logs
    from pycontrol.learning.logs import read_logs
    from pycontrol.learning.output_error import identify_logs
    from pycontrol.model.dynamics import NominalModel
    from pycontrol.motion.paths import Circle, TrainingCurve
    from pycontrol.motion.trajectory import fixed_period
    from pycontrol.plant import Fmu

    plant = {"m2": 2.628, "Kt1": 0.0936, "Kt2": 0.0549, "D1": 12.0, "D2": 12.0, "mu1": 0.48, "mu2": 0.48,
             "mu_s1": 0.24, "mu_s2": 0.24, "v_st": 0.02, "tau_max1": 3.0, "tau_max2": 3.0}
    model = NominalModel({"D1": 8.0, "D2": 8.0, "mu1": 0.32, "mu2": 0.32}, sign_smoothing=1e-3)
    limits = (plant["tau_max1"], plant["tau_max2"])   # (the model has none: they are the plant's)
    motions = [fixed_period(TrainingCurve((0.28, 0.12), 0.02, harmonic=2), period=10.0),
               fixed_period(TrainingCurve((0.30, 0.15), 0.03, harmonic=3), period=10.0),
               fixed_period(Circle((0.29, 0.14), 0.04), period=10.0)]
    long_s = QUICK_LOG_S if quick else 600.0
    if quick:
        motions = [fixed_period(TrainingCurve((0.28, 0.12), 0.02, harmonic=2), period=10.0, duration=QUICK_LOG_S)]
    # the child's own peak: VmHWM of /proc/self/status (its memory since its exec; Linux keeps
    # ru_maxrss across exec, so that would report this process's size when it forked)
    code = ("import resource, sys, time\n"
            "from pycontrol.learning.logs import read_logs\n"
            "from pycontrol.learning.output_error import identify_logs\n"
            "from pycontrol.model.dynamics import NominalModel\n"
            "model = NominalModel({'D1': 8.0, 'D2': 8.0, 'mu1': 0.32, 'mu2': 0.32}, sign_smoothing=1e-3)\n"
            "samples = read_logs([sys.argv[1]])\n"
            "began = time.perf_counter()\n"
            "identify_logs(model, samples, tau_max=(3.0, 3.0))\n"
            "seconds = time.perf_counter() - began\n"
            "try:\n"
            "    status = open('/proc/self/status').read().split('VmHWM:')[1]\n"
            "    peak = float(status.split()[0]) / 1024\n"
            "except (OSError, IndexError):\n"
            "    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024\n"
            "print(seconds, peak)\n")
    with tempfile.TemporaryDirectory() as folder, Fmu() as fmu:
        samples = read_logs(simulated_logs(folder, motions, model=model, plant=plant, fmu=fmu, noise=LOG_NOISE))
        if not quick:
            identify_logs(model, samples, tau_max=limits)
        began = time.perf_counter()
        identify_logs(model, samples, tau_max=limits)
        three = time.perf_counter() - began
        long_log = simulated_logs(folder, [fixed_period(TrainingCurve((0.28, 0.12), 0.02, harmonic=2), period=10.0,
                                                        duration=long_s)],
                                  model=model, plant=plant, fmu=fmu, noise=LOG_NOISE, stem="long")[0]
        done = subprocess.run([sys.executable, "-c", code, str(long_log)], capture_output=True, text=True,
                              env={**os.environ, "PYTHONPATH": str(ROOT)})
        if done.returncode != 0:
            raise SystemExit(f"the long log's identification failed:\n{done.stderr[-3000:]}")
    long_s_measured, peak_mb = map(float, done.stdout.strip().splitlines()[-1].split())
    full = not quick
    return {"identify_logs_s": three, "long_log_s": long_s, "long_log_samples": int(long_s * 1000),
            "identify_long_s": long_s_measured, "identify_long_rss_mb": peak_mb,
            "identify_600k_s": long_s_measured if full else None, "identify_600k_rss_mb": peak_mb if full else None}


def figure(result, scenario, path: str) -> None:
    """mismatch.toml's identification (the gnn network's record of it) drawn into ``path``."""
    from pycontrol.experiment import report
    from pycontrol.learning.identify import IdentifiedModel

    record = result.networks["gnn"].metadata.get("identification")
    if record is None:  # the held-out motion kept the nominal parameters
        print("gnn kept the nominal parameters on mismatch.toml: no identification to draw")
        return
    identified = IdentifiedModel.from_dict(record)
    report.save(report.identification_figure(identified, scenario.plant.parameters, title=(
        "mismatch.toml (the paper's training curve): the identified base parameters, and the coefficients they "
        "determine")), path)
    print(f"drew the identification into {path}")


def identification_seconds() -> float:
    """Wall time [s] of an identification from 10,000 teaching patterns (plant A along a
    10 s training curve), its compiled kernels already built (a second call)."""
    from pycontrol.control.controllers import NominalInverse
    from pycontrol.control.teaching import collect_patterns
    from pycontrol.learning.identify import identify
    from pycontrol.model.dynamics import NominalModel
    from pycontrol.motion.paths import TrainingCurve
    from pycontrol.motion.trajectory import fixed_period
    from pycontrol.plant import Fmu

    plant = {"m2": 2.628, "Kt1": 0.0936, "Kt2": 0.0549, "D1": 12.0, "D2": 12.0, "mu1": 0.48, "mu2": 0.48,
             "mu_s1": 0.24, "mu_s2": 0.24, "v_st": 0.02, "tau_max1": 3.0, "tau_max2": 3.0}
    model = NominalModel({"D1": 8.0, "D2": 8.0, "mu1": 0.32, "mu2": 0.32}, sign_smoothing=1e-3)
    with Fmu() as fmu:
        patterns = collect_patterns(NominalInverse(model), fixed_period(TrainingCurve((0.28, 0.12), 0.02, harmonic=2),
                                                                          period=10.0), params=plant, fmu=fmu)
    assert len(patterns.t) == 10000, len(patterns.t)
    identify(model, patterns)
    began = time.perf_counter()
    identify(model, patterns)
    return time.perf_counter() - began


def design_seconds(*, quick: bool) -> float:
    """Wall time [s] of a plan design for the region around (0.29, 0.14) m."""
    from pycontrol.learning import excitation
    from pycontrol.model.dynamics import NominalModel, default_parameters

    options = excitation.DesignOptions(region=(0.29, 0.14, 0.08), **(
        {"motions": 2, "starts": 1, "samples": 16, "duration": 10.0} if quick else {}))
    began = time.perf_counter()
    excitation.design(NominalModel(sign_smoothing=default_parameters()["v_fric"]), options)
    return time.perf_counter() - began


def reteach(name: str, cache) -> None:
    """gnn with the test motion among its training motions, round by round, and ILC."""
    from pycontrol.experiment.runner import run_scenario
    from pycontrol.experiment.scenario import TrainingMotion, load
    from pycontrol.plant import Fmu
    from pycontrol.resources import shipped_scenarios

    print(f"\nre-teaching on the job, {name}: the test motion added to the training plan "
          "(Cartesian E_rms [mm])")
    print(f"  {'rounds / trials':16s}{'gnn':>10s}{'inside':>8s}{'ILC':>10s}")
    with Fmu() as fmu:
        base = load(name, fmu=fmu)
        for k in (1, 2, 3):
            training = base.training.model_copy(update={
                "motions": [*base.training.motions, TrainingMotion(test_motion=True)], "rounds": k})
            controllers = base.controllers.model_copy(update={"compare": ["nominal", "gnn", "ilc"], "ilc_trials": k})
            scenario = base.model_copy(update={"training": training, "controllers": controllers})
            result = run_scenario(scenario, base_dir=shipped_scenarios()[name].parent, fmu=fmu, cache=cache)
            print(f"  {k:<16d}{result.e_rms_cart_mm('gnn'):10.3g}"
                  f"{100 * result.controllers['gnn'].coverage.inside:7.0f}%{result.e_rms_cart_mm('ilc'):10.3g}")
        print(f"  (nominal inverse: {result.e_rms_cart_mm('nominal'):.3g} mm)")


if __name__ == "__main__":
    main()
