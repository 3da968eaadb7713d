"""The argument parser of ``pycontrol``: every command with its options and exit codes
(:data:`EXIT_CODES`), each command's description its function's docstring; and
:func:`markdown`, the tables of docs/cli.md made from it."""

from __future__ import annotations

import argparse

from pycontrol.cli.options import (SHARED_OPTIONS, _add, _cache_options, _fmu_options, _out_option, _platforms_option,
                                   _positive_int, _scenario_argument)
from pycontrol.cli.scenario_commands import (_export, _identify, _plan, _run, _scenarios, _sweep, _table1, _train,
                                             _validate)
from pycontrol.cli.tool_commands import _build_fmu, _cache_command, _check_plant, _info, _simulate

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
               corners by design. Network fits that did not converge: one warning line on stderr
               that counts and names them (each in full with -v)
  train        0 trained (fits that did not converge: a warning line on stderr, as run); 2 error
  identify     0 written; 2 error
  sweep        0 every point ran; 1 a point or controller failed (sweep.csv's status; saturated
               ones are its saturated column); 2 an invalid sweep; 130 interrupted
  export       0 written; 2 an invalid scenario or a controller that cannot be exported
  plan         0 written; 2 error (e.g. no design within the limits)
  table1       0 written (fits that did not converge: named on each case's progress line on stderr;
               with -q one warning line, with -v each in full); 2 error
  cache        0 listed, cleared, or every entry verified; 1 verify found a bad entry (each is
               named by kind/key); 2 error
"""


def _version() -> str:
    from pycontrol import __version__

    return __version__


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


def _modelica_options(p, what: str, *, model: bool = True) -> None:
    """``--modelica DIR`` (and ``--model NAME``): a Modelica package other than the shipped one."""
    p.add_argument("--modelica", default=None, metavar="DIR",
                   help=f"{what}: a Modelica package folder, holding package.mo (default: the shipped ContourArm)")
    if model:
        p.add_argument("--model", default=None, metavar="NAME",
                       help="the top model inside the package (default: ServoArm); it must keep the FMU contract "
                            "(docs/own-arm.md)")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pycontrol",
        description="High-precision contour control of a two-link servo arm "
                    "(Zhang & Nakamura): plant FMU, realizable trajectories, Gaussian network feedforward.",
        epilog=EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"pycontrol {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = _command(sub, "build-fmu", _build_fmu, help="build the plant FMU from a Modelica package")
    _out_option(p, "fmus/ServoArm.fmu", metavar="FILE", what="FMU path to write")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=3,
                   help="FMI version of the archive: 3 (default) or 2; one archive holds one version")
    _modelica_options(p, "the package to build")
    _platforms_option(p)
    _cache_options(p)

    p = _command(sub, "check-plant", _check_plant, help="compare the FMU (ME and CS) with the reference simulation")
    _fmu_options(p)
    _modelica_options(p, "the package whose reference simulation the FMU is compared with (its source)", model=False)
    p.add_argument("--duration", type=float, default=2.0, help="simulated time [s] (default: %(default)s)")

    _command(sub, "scenarios", _scenarios, help="list the shipped scenarios")

    p = _command(sub, "info", _info, help="describe an FMU, a Modelica package, a scenario, a saved network or model, a run, "
                                      "or the cache")
    p.add_argument("path", nargs="?", metavar="PATH",
                   help="an FMU, a Modelica package folder, a scenario file or shipped name, an artifact file (.json), "
                        "a run's folder, or a cache folder")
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

    p = _command(sub, "run", _run, help="run scenarios: metrics, CSV, plots and an index.html page per scenario")
    _scenario_argument(p, many=True)
    _out_option(p, "results", what="output folder: DIR/<scenario>/ per scenario")
    p.add_argument("--plots", choices=("none", "summary", "all"), default="all",
                   help="pictures to draw: all, summary (contour.png and error.png, which the page leads with) or "
                        "none (default: %(default)s)")
    _fmu_options(p)

    p = _command(sub, "train", _train, help="train a scenario's networks and save them")
    _scenario_argument(p)
    _out_option(p, "results/SCENARIO/networks")
    _fmu_options(p)

    p = _command(sub, "identify", _identify,
                 help="identify the arm's physical parameters from a scenario or from logs")
    p.add_argument("source", metavar="SCENARIO|LOG", nargs="+",
                   help="scenario TOML file or shipped scenario name, or one or more CSV logs of one arm")
    _add(p, "--set")
    _out_option(p, "results/SOURCE/identified.json", metavar="FILE", what="identified model to write (JSON)")
    p.add_argument("--nominal", default=None, metavar="SCENARIO",
                   help="with logs: the scenario whose nominal model is the start, and whose limits.tau_max are the "
                        "torque limits (default: the Modelica defaults)")
    p.add_argument("--tau-max", default=None, metavar="A,B",
                   help="with logs: the torque limits [N.m]: samples at them are left out (the logged torques, else "
                        "the torque the servo demands under the logged commands)")
    p.add_argument("--column", action="append", default=[], metavar="ROLE=HEADER",
                   help="with logs: the header of a role (t u1 u2 q1 q2 qd1 qd2 qdd1 qdd2 tau1 tau2), repeatable")
    p.add_argument("--units", action="append", default=[], metavar="QUANTITY=UNIT",
                   help="with logs: the unit of a quantity (t: s|ms, u and q: rad|deg, qd: rad/s|deg/s, "
                        "qdd: rad/s2|deg/s2, tau: N.m|mN.m), repeatable")
    p.add_argument("--identification", choices=("output_error", "equation_error"), default="output_error",
                   help="with logs: output error (the simulated angles fitted to the measured ones, default) or "
                        "equation error (the command fitted on filtered, differentiated angles)")
    _fmu_options(p)

    p = _command(sub, "sweep", _sweep,
                 help="run a sweep file's points on Dask: sweep.csv, plots, index.html, per-point outputs")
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

