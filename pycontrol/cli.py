"""Command line: ``pycontrol <command>`` (also ``python -m pycontrol``).

Thin by design: each sub-command parses its arguments and calls the library; imports
are lazy so ``--help`` is instant. Expected failures (bad input, refused FMU calls)
print a clear message and exit 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pycontrol.errors import ContourError


def _build_fmu(args) -> int:
    from pycontrol.fmu.build import build_fmu, is_stale

    out = Path(args.out)
    if args.if_stale and not is_stale(out):
        return 0
    path = build_fmu(out, fmi_version=args.fmi_version)
    print(f"built {path}")
    return 0


def _check_plant(args) -> int:
    from pycontrol.plant_validation import check_plant

    report = check_plant(fmu=args.fmu, duration=args.duration)
    print(report.text())
    return 0 if report.ok else 1


def _validate(args) -> int:
    from pycontrol.scenario import ScenarioError, load

    problems = []
    for path in args.files:
        try:
            scenario = load(path)
        except ScenarioError as exc:
            problems += exc.problems
        else:
            print(f"{path}: ok ({scenario.name}: {scenario.path.kind}, {scenario.timing.law})")
    if problems:
        print("\n".join(problems), file=sys.stderr)
        return 2
    return 0


def _progress(total: int, desc: str):
    """A tqdm bar on a terminal, nothing otherwise."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, disable=not sys.stderr.isatty(), leave=False, unit="step")


def _run(args) -> int:
    from pycontrol.plant import Fmu
    from pycontrol.runner import run_scenario
    from pycontrol.scenario import ScenarioError, load

    scenarios, problems = [], []
    for path in args.files:  # validate them all before running any
        try:
            scenarios.append((Path(path), load(path)))
        except ScenarioError as exc:
            problems += exc.problems
    if problems:
        print("\n".join(problems), file=sys.stderr)
        return 2
    out = Path(args.out)
    with Fmu(args.fmu) as fmu:
        steps = sum(len(sc.controllers.compare) for _, sc in scenarios)
        with _progress(steps, "scenarios") as bar:
            def log(message: str) -> None:
                bar.set_postfix_str(message[:40])
                if message.startswith("running"):
                    bar.update(1)

            for path, scenario in scenarios:
                result = run_scenario(scenario, base_dir=path.parent, fmu=fmu, log=log)
                result.write(out / scenario.name)
                print(_run_line(result, out / scenario.name))
    return 0


def _run_line(result, folder: Path) -> str:
    parts = [f"{name} {r.metrics.e_rms_cart_mm:.3g} mm" + (" SATURATED" if r.saturated else "")
             for name, r in result.controllers.items()]
    return f"{result.scenario.name}: E_rms (x, y): " + ", ".join(parts) + f"  -> {folder}"


def _table1(args) -> int:
    from pycontrol.table1 import SCENARIO_DIR, run_all

    report = run_all(scenario_dir=args.scenarios or SCENARIO_DIR, fmu=args.fmu, parts=tuple(args.parts.split(",")),
                     keys=tuple(args.cases.split(",")) if args.cases else None, variants=not args.no_variants,
                     log=lambda line: print(line, file=sys.stderr, flush=True))
    written = report.write(args.json)
    print(report.text())
    print(f"wrote {len(written)} files into {Path(args.json).parent}/ ({Path(args.json).name}, "
          f"{Path(args.json).stem}.txt, and per case its summary, CSV, plots and networks)")
    return 0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pycontrol",
        description="High-precision contour control of a two-link servo arm "
                    "(Zhang & Nakamura): plant FMU, realizable trajectories, Gaussian network feedforward.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("build-fmu", help="build the plant FMU from the Modelica source",
                       description="Modelica (modelica/ContourArm) -> pymoca -> explicit ODE -> CasADi C code "
                                   "-> FMI 3.0 or 2.0 FMU (Model Exchange + Co-Simulation).")
    p.add_argument("--out", default="fmus/ServoArm.fmu", help="FMU path to write (default: %(default)s)")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=3,
                   help="FMI version of the archive: 3 (default) or 2; one archive holds one version")
    p.add_argument("--if-stale", action="store_true",
                   help="do nothing when the FMU is newer than every source it is built from")
    p.set_defaults(run=_build_fmu)

    p = sub.add_parser("check-plant", help="compare the FMU (ME and CS) with the reference simulation",
                       description="Simulate sine commands through the FMU's Model Exchange and "
                                   "Co-Simulation interfaces and through the CasADi reference, and print the errors.")
    p.add_argument("--fmu", default=None, help="FMU to check (default: fmus/ServoArm.fmu, built if missing)")
    p.add_argument("--duration", type=float, default=2.0, help="simulated time [s] (default: %(default)s)")
    p.set_defaults(run=_check_plant)

    p = sub.add_parser("validate", help="check scenario files; every problem is reported",
                       description="Load and validate scenario files without running them. Exit 2 if any is invalid.")
    p.add_argument("files", nargs="+", metavar="FILE", help="scenario TOML files")
    p.set_defaults(run=_validate)

    p = sub.add_parser("run", help="run scenario files: metrics, CSV and plots per scenario",
                       description="Run each scenario (all files are validated first) and write "
                                   "DIR/<scenario>/summary.json, one CSV per controller and PNG plots.")
    p.add_argument("files", nargs="+", metavar="FILE", help="scenario TOML files")
    p.add_argument("--out", default="results", metavar="DIR", help="output folder (default: %(default)s)")
    p.add_argument("--fmu", default=None, help="plant FMU (default: fmus/ServoArm.fmu, built if missing)")
    p.set_defaults(run=_run)

    p = sub.add_parser("table1", help="the paper's Table 1 (and Fig. 9, and a mismatched plant): GNN vs baselines",
                       description="Run the scenario files of Table 1's cases (train the Gaussian networks FC and "
                                   "NFC on the training curve, test every controller on the 2 cm circle) and print "
                                   "the errors beside the paper's; also Fig. 9's friction variants and a plant that "
                                   "differs from the nominal model. Writes JSON, a text report, and per case the "
                                   "scenario outputs (summary, CSV, plots, networks).")
    p.add_argument("--json", required=True, metavar="PATH", help="JSON file to write (other outputs go beside it)")
    p.add_argument("--fmu", default=None, help="plant FMU (default: fmus/ServoArm.fmu, built if missing)")
    p.add_argument("--parts", default="table1,fig9,mismatch",
                   help="comma-separated parts to run: table1, fig9, mismatch (default: all)")
    p.add_argument("--cases", default=None,
                   help="comma-separated case keys to run within the parts (case1 case2 case3 fig9_mixed "
                        "fig9_coulomb fig9_viscous mismatch; default: all)")
    p.add_argument("--scenarios", default=None, metavar="DIR",
                   help="folder of the case scenario files (default: the project's scenarios/)")
    p.add_argument("--no-variants", action="store_true", help="skip the variants beyond the paper")
    p.set_defaults(run=_table1)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pycontrol`` console script; returns the exit code."""
    args = _parser().parse_args(argv)
    try:
        return args.run(args)
    except ContourError as exc:
        print(f"pycontrol {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
