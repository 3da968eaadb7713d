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
    path = build_fmu(out)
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


def _table1(args) -> int:
    from pycontrol.table1 import Setup, run_all

    setup = Setup(rounds=args.rounds, variants=not args.no_variants)
    report = run_all(setup, fmu=args.fmu, parts=tuple(args.parts.split(",")),
                     cases=tuple(args.cases.split(",")) if args.cases else None,
                     log=lambda line: print(line, file=sys.stderr, flush=True))
    written = report.write(args.json)
    print(report.text())
    print(f"wrote {len(written)} files into {Path(args.json).parent}/ ({Path(args.json).name} and "
          f"{Path(args.json).stem}.txt, PNG plots, networks/)")
    return 0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pycontrol",
        description="High-precision contour control of a two-link servo arm "
                    "(Zhang & Nakamura): plant FMU, realizable trajectories, Gaussian network feedforward.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("build-fmu", help="build the plant FMU from the Modelica source",
                       description="Modelica (modelica/ContourArm) -> pymoca -> explicit ODE -> CasADi C code "
                                   "-> FMI 3.0 FMU (Model Exchange + Co-Simulation).")
    p.add_argument("--out", default="fmus/ServoArm.fmu", help="FMU path to write (default: %(default)s)")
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

    p = sub.add_parser("table1",
                       help="the paper's Table 1 (and Fig. 9, and a mismatched plant): GNN vs baselines",
                       description="Train the Gaussian networks (FC and NFC) on the training curve for each case of "
                                   "Table 1, test every controller on the 2 cm circle, print the errors beside the "
                                   "paper's; also Fig. 9's friction variants and a plant that differs from the "
                                   "nominal model. Writes JSON, a text report, PNG plots and the trained networks.")
    p.add_argument("--json", required=True, metavar="PATH", help="JSON file to write (other outputs go beside it)")
    p.add_argument("--fmu", default=None, help="plant FMU (default: fmus/ServoArm.fmu, built if missing)")
    p.add_argument("--parts", default="table1,fig9,mismatch",
                   help="comma-separated parts to run: table1, fig9, mismatch (default: all)")
    p.add_argument("--cases", default=None,
                   help="comma-separated case keys to run within the parts (case1 case2 case3 fig9_mixed "
                        "fig9_coulomb fig9_viscous mismatch; default: all)")
    p.add_argument("--rounds", type=int, default=1,
                   help="collect/refit rounds of the training (default: %(default)s)")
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
