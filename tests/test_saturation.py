"""Saturation is never silent (issue 22): a run whose controller reaches the plant's torque
limit says so on its CLI line, in summary.json, in sweep.csv's saturated column and on the
plots; torque.png draws the plant's limits and the planned ones."""

import json
import subprocess
import sys

import numpy as np

CIRCLE = """
[path]
kind = "circle"
centre = [0.28, 0.12]
radius = 0.02
[timing]
law = "fixed_period"
period = {period}
[limits]
tau_max = [2.0, 1.0]
saturation = "warn"
[controllers]
compare = ["nominal"]
"""


def run_cli(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "pycontrol", *map(str, args)], capture_output=True, text=True,
                          **kwargs)


def test_a_saturated_run_says_so_on_its_line_in_the_summary_and_on_the_plots(tmp_path, fmu_path):
    scenario = tmp_path / "fast.toml"
    scenario.write_text(CIRCLE.format(period=0.3))
    proc = run_cli("run", scenario, "--out", tmp_path / "out", "--fmu", fmu_path)
    assert proc.returncode == 0, proc.stderr[-3000:]  # documented: it ran (pycontrol --help, exit codes)
    assert "nominal" in proc.stdout and "SATURATED (joint 1" in proc.stdout, proc.stdout
    assert "warning: timing.law = 'fixed_period'" in proc.stderr  # forecast before the run
    summary = json.loads((tmp_path / "out" / "fast" / "summary.json").read_text())
    assert summary["controllers"]["nominal"]["saturated"] is True
    for png in ("contour.png", "error.png", "torque.png"):
        assert (tmp_path / "out" / "fast" / png).stat().st_size > 10_000


def test_the_sweep_csv_has_a_saturated_column_and_its_plot_rings_the_saturated_points(tmp_path, fmu_path):
    from pycontrol.experiment.sweep import read_sweep_csv
    from pycontrol.experiment.sweep_plots import sweep_figures
    from pycontrol.experiment.sweep_spec import load_sweep

    sweep = tmp_path / "periods.toml"
    sweep.write_text(CIRCLE.format(period=1.0) + '\n[sweep]\ngrid = { "timing.period" = [0.3, 10.0] }\n')
    proc = run_cli("sweep", sweep, "--out", tmp_path / "out", "--workers", "1", "--fmu", fmu_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = read_sweep_csv(tmp_path / "out" / "sweep.csv")
    assert [(r["timing.period"], r["saturated"], r["status"]) for r in rows] == \
        [("0.3", "True", "ok"), ("10.0", "False", "ok")]
    spec = load_sweep(sweep, fmu=fmu_path)
    parsed = [{**r, "saturated": r["saturated"] == "True",
               **{m: float(r[m]) for m in ("e_rms_cart_mm", "contour_err_max_mm")}} for r in rows]
    figure = sweep_figures(spec, parsed)["e_rms_cart_mm"]
    labels = figure.axes[0].get_legend_handles_labels()[1]
    assert "saturated (torque at its limit)" in labels, labels
    ringed = [line for line in figure.axes[0].lines if line.get_label().startswith("saturated")]
    assert list(ringed[0].get_xdata()) == [0.3]


def test_torque_png_draws_the_plant_limits_and_the_planned_ones():
    from pycontrol.experiment.report import contour_figure, torque_figure

    t = np.linspace(0, 1, 50)
    tau = np.column_stack([np.sin(t), np.cos(t)])
    figure = torque_figure(t, {"nominal (saturated)": tau}, (2.0, 1.0), planned=(1.5, 0.8))
    for j, (plant, planned) in enumerate(((2.0, 1.5), (1.0, 0.8))):
        levels = {line.get_label(): abs(line.get_ydata()[0]) for line in figure.axes[j].lines
                  if not line.get_label().startswith("_")}
        assert levels["plant limit (saturation)"] == plant and levels["planned within (limits.tau_max)"] == planned
    assert "nominal (saturated)" in figure.axes[0].get_legend_handles_labels()[1]
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(figure).draw()  # the legend lies outside both panels (it hid the curves)
    legend = figure.axes[0].get_legend().get_window_extent()
    assert not any(legend.overlaps(ax.get_window_extent()) for ax in figure.axes[:2])
    same = torque_figure(t, {"nominal": tau}, (2.0, 1.0), planned=(2.0, 1.0)).axes[0].get_legend_handles_labels()[1]
    assert "planned within (limits.tau_max = the plant's)" in same
    # the contour panels name the measure they show: the tracking error, not a "deviation"
    p = np.column_stack([np.cos(t), np.sin(t)])
    title = contour_figure(p, {"nominal": p + 1e-4}, title="x").axes[0].get_title()
    assert "largest tracking error 0.141 mm" in title and "deviation" not in title
    # and beside it the table's measure, the largest contour error, when given
    title = contour_figure(p, {"nominal": p + 1e-4}, contour_max_mm={"nominal": 0.1}).axes[0].get_title()
    assert "largest contour error 0.1 mm" in title


def test_the_measures_have_one_name_each_defined_in_the_docs():
    from pathlib import Path

    from pycontrol.control.metrics import TrackingMetrics
    from pycontrol.experiment.runner import ControllerResult
    from pycontrol.experiment.sweep import METRICS
    from pycontrol.experiment.sweep_plots import PLOTTED

    docs = (Path(__file__).resolve().parent.parent / "docs" / "measures.md").read_text()
    result = ControllerResult("nominal", TrackingMetrics(1e-3, 0.5, 0.1, (0.5, 0.2)), contour_err_sharp_max_mm=2.0)
    for key in [*result.summary(), *METRICS]:
        if key != "label":
            assert f"`{key}`" in docs, key
    for name in ("**E_rms**", "**contour error**", "**error to the sharp polyline**", "**tracking error**",
                 "E_rms = sqrt(", "c_k = min_s", "largest tracking error", "forecast coverage"):
        assert name in docs, name
    for _, title in PLOTTED.values():  # the sweep plots' titles use the names the docs define
        assert "E_rms" in title or "contour error" in title, title


def test_a_fit_that_did_not_converge_is_said_on_the_command_line():
    from pycontrol.cli import _fit_lines
    from pycontrol.learning.training import unconverged

    rounds = [{"method": "lm", "joints": [
        {"converged": True, "message": "ok"},
        {"converged": False, "message": "The maximum number of function evaluations is exceeded."}]}]
    assert unconverged(rounds) == ["round 1, joint 2: The maximum number of function evaluations is exceeded."]
    (line,) = _fit_lines("gnn_fc", rounds, "case1: ")
    assert line.startswith("case1: gnn_fc: warning: the fit did not converge (round 1, joint 2: The maximum")
    assert "not a minimum" in line
    assert _fit_lines("gnn_fc", [{"joints": [{"converged": True}]}]) == [] and unconverged([]) == []


def test_fits_that_did_not_converge_are_one_line_unless_verbose(capsys, monkeypatch):
    """Three fits, two stopped early: one stderr line counting and naming them; with
    ``--verbose`` each in full; nothing when every fit converged."""
    from pycontrol.cli import options
    from pycontrol.cli.scenario_commands import _warn_fits

    stopped = [{"joints": [{"converged": False, "message": "The maximum number of function evaluations is exceeded."}]}]
    fits = {"case1: gnn_fc": stopped, "case1: gnn_nfc": [{"joints": [{"converged": True}]}], "case2: gnn_fc": stopped}
    monkeypatch.setattr(options, "_verbosity", 1)
    _warn_fits(fits)
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("warning: 2 of 3 network fits stopped before converging (case1: gnn_fc, case2: gnn_fc)")
    assert "-v" in line
    monkeypatch.setattr(options, "_verbosity", 2)
    _warn_fits(fits)
    lines = capsys.readouterr().err.splitlines()
    assert [x.split(": warning")[0] for x in lines] == ["case1: gnn_fc", "case2: gnn_fc"]
    _warn_fits({"case1: gnn_nfc": fits["case1: gnn_nfc"]})
    assert capsys.readouterr().err == ""


HEXAGON = """[path]
kind = "polyline"
points = [[0.31, 0.14], [0.295, 0.166], [0.265, 0.166], [0.25, 0.14], [0.265, 0.114], [0.295, 0.114]]
closed = true
corner = { eps_max = 0.002 }
[timing]
law = "optimal"
[limits]
torque_margin = {margin}
[plant]   # twice the paper's friction; the model is the paper's
D1 = 0.016
D2 = 0.016
mu1 = 0.0016
mu2 = 0.0016
[nominal]
base = "paper"
[controllers]
compare = ["nominal"]
"""


def test_a_plan_at_the_whole_torque_limit_says_so_and_a_margin_leaves_room(tmp_path, fmu_path):
    """A hexagon at minimum time on a plant with twice the model's friction: every
    controller saturates, and the run says the plan used the whole limit and names
    limits.torque_margin; with a 10 % margin nothing saturates (the plant's own torques,
    summary.json, are the oracle) and no note is said."""
    for margin, saturated in ((0.0, True), (0.1, False)):
        (tmp_path / "hex.toml").write_text(HEXAGON.replace("{margin}", str(margin)))
        proc = run_cli("run", tmp_path / "hex.toml", "--out", tmp_path / str(margin), "--fmu", fmu_path)
        assert proc.returncode == 0, proc.stderr
        summary = json.loads((tmp_path / str(margin) / "hex" / "summary.json").read_text())
        assert summary["controllers"]["nominal"]["saturated"] is saturated, proc.stdout
        assert ("set limits.torque_margin" in proc.stderr) is saturated, proc.stderr
        assert any("every controller reached the torque limit" in n for n in summary["notes"]) is saturated


def test_the_decisions_of_gnn_are_one_console_line():
    """`pycontrol run` says what gnn's held-out decisions kept, from its training record
    (the record is the oracle); controllers without such decisions say nothing."""
    from pycontrol.cli.scenario_commands import _decisions

    kept = [{"identification": {"chosen": True, "base": ["m2", "D1", "mu1"], "held": {"Kv1": "..."},
                                "held_out_error": {"nominal": 0.35, "identified": 0.0012}},
             "correction": {"chosen": False, "held_out_error": {"model": 0.0012, "corrected": 0.0015}}}]
    assert _decisions(kept) == ("identified (3 of 4 parameters estimated; held-out 0.0012 against 0.35 for the "
                                "nominal model); no local correction (held-out 0.0015 against 0.0012 without it)")
    dropped = [{"identification": {"chosen": False, "reason": "no log"}, "correction": {"chosen": True}}]
    assert _decisions(dropped) == "nominal parameters (identification not kept: no log); local correction kept"
    assert _decisions([{"joints": []}]) is None and _decisions([]) is None
