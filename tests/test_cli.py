"""The command line's conventions (issue 19): ``--version``; ``info`` on every kind of
path; ``simulate`` equal to fmpy's ``simulate_fmu``; ``--set`` equal to the key written in
TOML, byte for byte in summary.json; ``cache verify`` finding a corrupted entry; the shared
options the same in every command's ``--help`` and in docs/cli.md."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from pycontrol import __version__
from pycontrol.cli import SHARED_OPTIONS, _parser, main

ROOT = Path(__file__).resolve().parents[1]

CIRCLE = """\
name = "circle"
[path]
kind = "circle"
centre = [0.28, 0.12]
radius = 0.02
[timing]
law = "fixed_period"
period = {period}
[controllers]
compare = ["nominal"]
"""


def _commands() -> dict:
    return _parser()._subparsers._group_actions[0].choices


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"pycontrol {__version__}"


def test_info_fmu_lists_variables_parameters_units_bounds_and_platforms(fmu_path, capsys):
    from pycontrol.experiment.describe import describe

    info = describe(fmu_path)
    assert info["kind"] == "FMU" and info["fmi_version"] == "3.0"
    assert "x86_64-linux" in info["platforms"] and "c-code" in info["platforms"]
    d1 = next(v for v in info["parameters"] if v["name"] == "D1")
    assert d1["unit"] == "N.m.s/rad" and d1["min"] == "0.0" and d1["start"] is not None
    assert {"u1", "u2", "q1", "q2"} <= {v["name"] for v in info["variables"]}
    assert main(["info", str(fmu_path)]) == 0
    out = capsys.readouterr().out
    assert "platforms" in out and "x86_64-linux" in out and re.search(r"\n  D1 +parameter .*N\.m\.s/rad", out)


def test_info_scenario_resolves_settings_with_set(fmu_path, capsys):
    assert main(["info", "table1_case1", "--set", "timing.period=3.5"]) == 0
    out = capsys.readouterr().out
    settings = json.loads(out[out.index("\n") + 1:])
    assert settings["timing"]["period"] == 3.5 and "simulation" in settings  # defaults included


@pytest.mark.parametrize("name", ["gnn", "residual", "table", "identified"])
def test_info_each_artifact_kind(tmp_path, capsys, name):
    from test_artifacts import _examples

    from pycontrol.experiment.describe import describe
    from pycontrol.learning.identify import IdentifiedModel
    from pycontrol.model.dynamics import NominalModel

    examples = _examples()
    parameters = NominalModel().parameters
    examples["identified"] = IdentifiedModel(parameters=parameters, start=parameters,
                                             metadata={"log": "arm.csv", "scenario": "table1_case1"})
    artifact = examples[name]
    if hasattr(artifact, "metadata") and name != "identified":
        object.__setattr__(artifact, "metadata", {**artifact.metadata, "scenario": "table1_case1"})
    path = artifact.save(tmp_path / f"{name}.json")
    info = describe(path)
    assert info["kind"] == artifact.KIND and info["format"] == artifact.FORMAT
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"{artifact.KIND} ({artifact.FORMAT})")
    if name != "table":  # the ILC table carries no metadata: its t grid is what it was made on
        assert info["metadata"]["scenario"] == "table1_case1" and "table1_case1" in out
    else:
        assert "array (5,)" in out


def test_info_and_cache_on_a_cache_folder(tmp_path, capsys):
    from pycontrol.cache import Cache

    cache = Cache(tmp_path / "c")
    cache.put_json("networks", "ab" * 32, {"x": 1}, record={"scenario": "s"})
    cache.put("kernels", "cd" * 32, b"\0" * 100, suffix=".so")
    assert main(["info", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "2 entries" in out and re.search(r"kernels +1 entries +100 B", out) and "networks" in out
    assert main(["info", "--cache", str(tmp_path / "c")]) == 0
    assert capsys.readouterr().out == out
    assert main(["cache", "list", "--cache", str(tmp_path / "c")]) == 0
    assert f"networks/{'ab' * 32}" in capsys.readouterr().out
    assert main(["cache", "clear", "--kind", "kernels", "--cache", str(tmp_path / "c")]) == 0
    assert [e["kind"] for e in cache.entries()] == ["networks"]


def test_cache_verify_finds_a_corrupted_entry(tmp_path, capsys):
    from pycontrol.cache import Cache

    cache = Cache(tmp_path)
    good, bad = "0a" * 32, "0b" * 32
    cache.put_json("networks", good, {"w": [1.0, 2.0]})
    path = cache.put("kernels", bad, bytes(range(200)), suffix=".so")
    assert main(["cache", "verify", "--cache", str(tmp_path)]) == 0
    capsys.readouterr()
    data = bytearray(path.read_bytes())
    data[17] ^= 0x01  # one byte
    path.write_bytes(bytes(data))
    assert main(["cache", "verify", "--cache", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert f"kernels/{bad}: data does not match its SHA-256" in out and good not in out
    assert "1 bad of 2 entries" in out
    assert main(["cache", "verify", "--remove", "--cache", str(tmp_path)]) == 1
    assert [e["key"] for e in cache.entries()] == [good]


def test_simulate_equals_fmpy_simulate_fmu_and_writes_what_a_log_reader_reads(fmu_path, tmp_path, capsys):
    """An input CSV in fmpy's format (``time,u1,u2``) and one in the project's (a run's
    CSV: ``t[s],u1[rad],...`` among other columns) give what fmpy.simulate_fmu gives; the
    output (``t[s]``, ``name[unit]``, the inputs first) is read as a log with no renaming;
    an input without its column, or in another unit, exits 2 naming the header expected."""
    from fmpy import simulate_fmu
    from fmpy.util import read_csv

    from pycontrol.learning.logs import read_logs
    from pycontrol.plant.result import PlantResult

    t = np.round(np.arange(0.0, 0.5 + 1e-9, 0.01), 12)
    u = np.column_stack([0.2 * np.sin(6 * t), -0.1 * t])
    lines = ["time,u1,u2"] + [f"{ti!r},{a!r},{b!r}" for ti, (a, b) in zip(t.tolist(), u.tolist())]
    (tmp_path / "in.csv").write_text("\n".join(lines) + "\n")
    out = tmp_path / "out.csv"
    assert main(["simulate", str(fmu_path), "--input", str(tmp_path / "in.csv"), "--set", "D1=0.012",
                 "--set", "q1_0=0.1", "--stop-time", "0.5", "--output-interval", "0.01", "--output", str(out)]) == 0
    assert out.read_text().startswith("t[s],u1[rad],u2[rad],q1[rad],q2[rad],qd1[rad/s],qd2[rad/s],x[m],y[m]\n")
    theirs = simulate_fmu(str(fmu_path), stop_time=0.5, output_interval=0.01, input=read_csv(str(tmp_path / "in.csv")),
                          start_values={"D1": 0.012, "q1_0": 0.1})
    (log,) = read_logs([out])
    assert len(log.t) == len(theirs) == 51
    for j, name in enumerate(("q1", "q2")):
        assert np.max(np.abs(log.q[:, j] - theirs[name])) <= 1e-12, name
    assert np.max(np.abs(log.u - u)) <= 1e-12 and abs(log.q[0, 0] - 0.1) < 1e-12
    # a run's CSV as the input: its other columns are left out, and said
    zeros = np.zeros_like(u)
    PlantResult(t=t, u=u, q=zeros, qd=zeros, qdd=zeros, tau=zeros, x=t * 0, y=t * 0).to_csv(tmp_path / "run.csv")
    capsys.readouterr()
    again = tmp_path / "again.csv"
    assert main(["simulate", str(fmu_path), "--input", str(tmp_path / "run.csv"), "--set", "D1=0.012",
                 "--set", "q1_0=0.1", "--stop-time", "0.5", "--output-interval", "0.01", "--output", str(again)]) == 0
    assert "left out: q1[rad], q2[rad]" in capsys.readouterr().err
    assert np.array_equal(read_logs([again])[0].q, log.q)
    for header, said in (("t[s],v1[rad],u2[rad]", "no column for the FMU's input u1 (expected 'u1[rad]' or 'u1')"),
                         ("t[s],u1[deg],u2[rad]", "column 'u1[deg]': unit 'deg', the FMU's input u1 is in 'rad'"),
                         ("t[ms],u1,u2", "first column 't[ms]'")):
        (tmp_path / "bad.csv").write_text(header + "\n0.0,0.1,0.2\n0.5,0.1,0.2\n")
        assert main(["simulate", str(fmu_path), "--input", str(tmp_path / "bad.csv"), "--stop-time", "0.1"]) == 2
        assert said in capsys.readouterr().err, header
    assert main(["simulate", str(fmu_path), "--set", "nonexistent=1", "--stop-time", "0.1"]) == 2


def test_a_runs_csv_goes_through_identify_and_simulate_and_back_without_renaming(fmu_path, tmp_path, capsys):
    """One CSV convention: a run's CSV is a log for `identify` and an input for `simulate`,
    whose output is a log for `identify` again: the angles simulated equal the run's (the
    same plant, held commands and start state), and both identifications (equation error)
    give the plant's command coefficients (its true parameters the oracle) within 1 %."""
    import json

    (tmp_path / "c.toml").write_text(CIRCLE.format(period=3.0) + "[plant]\nD1 = 0.012\n")
    assert main(["run", str(tmp_path / "c.toml"), "--out", str(tmp_path / "out"), "--fmu", str(fmu_path), "-q"]) == 0
    run_csv = tmp_path / "out" / "circle" / "nominal.csv"
    common = ["--identification", "equation_error", "--tau-max", "2,1"]
    assert main(["identify", str(run_csv), *common, "--out", str(tmp_path / "a.json")]) == 0
    first = np.loadtxt(run_csv, delimiter=",", skiprows=1, max_rows=1)
    header = run_csv.read_text().split("\n", 1)[0].split(",")
    start = []  # the run's start state (the plant starts on the trajectory, moving)
    for column in ("q1[rad]", "q2[rad]", "qd1[rad/s]", "qd2[rad/s]"):
        start += ["--set", f"{column.split('[')[0]}_0={float(first[header.index(column)])!r}"]
    assert main(["simulate", str(fmu_path), "--input", str(run_csv), "--set", "D1=0.012", *start, "--stop-time", "3",
                 "--output-interval", "0.001", "--output", str(tmp_path / "sim.csv")]) == 0
    ran, simulated = (np.loadtxt(f, delimiter=",", skiprows=1) for f in (run_csv, tmp_path / "sim.csv"))
    gap = np.abs(ran[:, [header.index("q1[rad]"), header.index("q2[rad]")]] - simulated[:, 3:5]).max()
    print(f"largest angle difference, run against simulate: {gap:.3g} rad")
    assert main(["identify", str(tmp_path / "sim.csv"), *common, "--out", str(tmp_path / "b.json")]) == 0
    from pycontrol.control.artifacts import load_artifact
    from pycontrol.learning.identify import IdentifiedModel, coefficients
    from pycontrol.model.dynamics import NominalModel

    true = coefficients(NominalModel({"D1": 0.012}, sign_smoothing=1e-3))
    for name in "ab":
        got = load_artifact(tmp_path / f"{name}.json", expect=IdentifiedModel).coefficients()
        worst = max(abs(got[k] / v - 1) for k, v in true.items() if not k.startswith(("coulomb", "static")))
        print(name, f"largest relative coefficient error {worst:.2e}")
        assert worst <= 0.01
    assert gap <= 1e-9


def test_set_equals_the_key_written_in_toml_byte_for_byte(fmu_path, tmp_path, capsys):
    (tmp_path / "base.toml").write_text(CIRCLE.format(period=1.0))
    (tmp_path / "written.toml").write_text(CIRCLE.format(period=1.25))
    common = ["--fmu", str(fmu_path), "-q"]
    assert main(["run", str(tmp_path / "base.toml"), "--set", "timing.period=1.25", "--out", str(tmp_path / "a"),
                 *common]) == 0
    assert main(["run", str(tmp_path / "written.toml"), "--out", str(tmp_path / "b"), *common]) == 0
    assert main(["run", str(tmp_path / "base.toml"), "--out", str(tmp_path / "c"), *common]) == 0
    a, b, c = ((tmp_path / d / "circle" / "summary.json").read_bytes() for d in "abc")
    assert a == b and a != c
    capsys.readouterr()
    # a bad name is bad input, named, on every command that takes --set
    for command in (["validate"], ["run"], ["train"], ["export"]):
        assert main([*command, str(tmp_path / "base.toml"), "--set", "bogus.key=1", *common]) == 2, command
        assert "--set bogus.key" in capsys.readouterr().err
    assert main(["sweep", "sweep_friction", "--set", "bogus.key=1", *common]) == 2
    assert "--set bogus.key" in capsys.readouterr().err


def test_set_on_a_sweep_sets_every_point(fmu_path):
    from pycontrol.experiment.overrides import load_sweep

    spec = load_sweep("sweep_friction", fmu=fmu_path, overrides={"timing.period": 4.5})
    assert {p.scenario.timing.period for p in spec.points} == {4.5}


def test_set_values_are_toml_else_strings():
    from pycontrol.experiment.overrides import parse_assignments

    assert parse_assignments(["a.b=8", "a.c=8.5", "a.d=true", 'a.e="x"', "a.f=fixed_period", "a.g=[1, 2]"]) == \
        {"a.b": 8, "a.c": 8.5, "a.d": True, "a.e": "x", "a.f": "fixed_period", "a.g": [1, 2]}


def _options(parser) -> dict[str, dict]:
    """Option string -> {default, metavar, help} of a command's parser."""
    out = {}
    for action in parser._actions:
        for flag in action.option_strings:
            out[flag] = {"default": action.default, "metavar": action.metavar, "help": action.help,
                         "nargs": action.nargs}
    return out


#: Where a shared option's help is, by design, the command's own.
OWN_HELP = {("simulate", "--set"), ("info", "--cache")}


def test_shared_options_have_the_same_names_and_defaults_everywhere():
    commands = _commands()
    for name, parser in commands.items():
        options = _options(parser)
        assert "--quiet" in options and "-q" in options and "--verbose" in options and "-v" in options, name
        for flag, spec in SHARED_OPTIONS.items():
            if flag not in options or (name, flag) in OWN_HELP:
                continue
            assert options[flag]["default"] == spec.get("default", False), (name, flag)
            assert options[flag]["help"] == spec["help"], (name, flag)
            assert options[flag]["metavar"] == spec.get("metavar"), (name, flag)
        if "--no-cache" in options or "--fmu" in options:
            assert "--cache" in options and "--no-cache" in options, name
        if "--out" in options:  # every default says where, under results/ (build-fmu: fmus/)
            assert re.search(r"\(default: (results|fmus)\b", options["--out"]["help"]), name
    takes = {flag: {n for n, p in commands.items() if flag in _options(p)} for flag in SHARED_OPTIONS}
    assert {"run", "validate", "train", "export", "sweep"} <= takes["--set"]
    assert {"check-plant", "validate", "run", "train", "identify", "sweep", "export", "table1"} <= takes["--fmu"]
    assert takes["--jobs"] == {"sweep", "table1"}
    assert {"build-fmu", "check-plant", "validate", "run", "train", "identify", "sweep", "export", "plan",
            "table1", "simulate"} <= takes["--no-cache"]


def test_help_of_every_command_shows_the_shared_options(capsys):
    for name, parser in _commands().items():
        text = parser.format_help()
        assert "-q, --quiet" in text and "-v, --verbose" in text, name
        assert text.count("exit codes: ") == 1, name


def test_export_defaults_to_the_projects_controller():
    from pycontrol.experiment.registry import DEFAULT_LEARNED

    export = _options(_commands()["export"])
    assert export["--controller"]["default"] == DEFAULT_LEARNED == "gnn"


def test_deprecated_aliases_warn(capsys):
    args = _parser().parse_args(["sweep", "x", "--workers", "2"])
    assert args.workers == 2 and args.jobs is None
    args = _parser().parse_args(["table1", "--json", "x.json"])
    assert args.json == "x.json"
    assert "deprecated" in _commands()["sweep"].format_help()
    assert main(["sweep", "no_such_sweep", "--workers", "1"]) == 2
    assert "--workers is deprecated, use --jobs" in capsys.readouterr().err
    assert main(["table1", "--json", "x.json", "--cases", "case9"]) == 2
    assert "--json is deprecated, use --out" in capsys.readouterr().err


def test_docs_cli_md_lists_every_command_and_the_shared_options():
    from pycontrol.cli import EXIT_CODES, markdown

    text = (ROOT / "docs" / "cli.md").read_text()
    assert markdown() in text, "docs/cli.md's tables differ from the parser: python scripts/cli_docs.py"
    assert EXIT_CODES in text
    commands = _commands()
    for name, parser in commands.items():
        row = next((line for line in text.splitlines() if line.startswith(f"| `{name}`")), None)
        assert row is not None, f"docs/cli.md has no row for {name}"
        for flag in SHARED_OPTIONS:
            assert (f"`{flag}`" in row) == (flag in _options(parser)), (name, flag)
    for flag, spec in SHARED_OPTIONS.items():
        assert f"| `{flag}` |" in text, flag


def test_quiet_and_verbose_together_are_bad_input(capsys):
    assert main(["scenarios", "-q", "-v"]) == 2


def test_no_cache_on_validate_and_check_plant_leaves_the_cache_alone(tmp_path, capsys):
    (tmp_path / "circle.toml").write_text(CIRCLE.format(period=1.0))
    cache = tmp_path / "cache"
    assert main(["validate", str(tmp_path / "circle.toml"), "--no-cache", "--cache", str(cache)]) == 0
    assert "circle.toml: ok" in capsys.readouterr().out
    assert main(["check-plant", "--no-cache", "--cache", str(cache), "--duration", "0.2", "-q"]) == 0
    assert not (cache / "fmus").exists() and not (cache / "networks").exists()  # code (kernels) may be there


def test_quiet_and_verbose(fmu_path, tmp_path, capsys):
    (tmp_path / "circle.toml").write_text(CIRCLE.format(period=1.0))
    args = ["run", str(tmp_path / "circle.toml"), "--fmu", str(fmu_path), "--out", str(tmp_path / "o")]
    assert main([*args, "-v"]) == 0
    verbose = capsys.readouterr()
    assert "running" in verbose.err and "circle: E_rms" in verbose.out
    assert main([*args, "-q"]) == 0
    quiet = capsys.readouterr()
    assert quiet.err == "" and quiet.out == verbose.out


def test_plots_draws_the_pictures_asked_for_and_the_page_shows_only_those(fmu_path, tmp_path):
    """``--plots summary`` draws contour.png and error.png (an earlier run's torque.png is
    removed), ``--plots none`` no picture; index.html shows what was drawn; the default
    is all of them."""
    (tmp_path / "circle.toml").write_text(CIRCLE.format(period=1.0))
    folder = tmp_path / "o" / "circle"
    folder.mkdir(parents=True)
    (folder / "torque.png").write_bytes(b"an earlier run's picture")
    args = ["run", str(tmp_path / "circle.toml"), "--fmu", str(fmu_path), "--out", str(tmp_path / "o"), "-q"]
    for plots, drawn in (("summary", ["contour.png", "error.png"]), ("none", [])):
        assert main([*args, "--plots", plots]) == 0
        assert sorted(p.name for p in folder.glob("*.png")) == drawn, plots
        assert re.findall(r'<img src="([^"]+)"', (folder / "index.html").read_text()) == drawn, plots
    assert _options(_commands()["run"])["--plots"]["default"] == "all"


def test_export_takes_the_plant_fmu(fmu_path, tmp_path, capsys):
    (tmp_path / "circle.toml").write_text(CIRCLE.format(period=1.0))
    out = tmp_path / "export"
    assert main(["export", str(tmp_path / "circle.toml"), "--controller", "nominal", "--fmu", str(fmu_path),
                 "--out", str(out), "-q"]) == 0
    assert (out / "ServoArm.fmu").read_bytes() == fmu_path.read_bytes() and (out / "system.ssp").is_file()


def test_a_slow_check_says_what_it_is_doing_and_a_quick_one_says_nothing(capsys, monkeypatch):
    import time

    from pycontrol.cli import options

    monkeypatch.setattr(options, "SLOW_CHECK_S", 0.05)
    monkeypatch.setattr(options, "_verbosity", 1)
    with options._slow_note("a.toml: checking ..."):
        pass
    time.sleep(0.1)
    assert capsys.readouterr().err == ""
    with options._slow_note("a.toml: checking ..."):
        time.sleep(0.2)
    assert capsys.readouterr().err == "a.toml: checking ...\n"
