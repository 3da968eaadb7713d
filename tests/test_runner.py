"""Every scenario file runs end to end and leaves a complete summary (issue 5); runs are
reproducible; the Fig. 7 scenarios show what realizable trajectories are for."""

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: the shipped scenario files (sweep files, with a [sweep] table, are tested in test_sweep.py)
SCENARIOS = sorted(p for p in (ROOT / "scenarios").glob("*.toml") if "sweep" not in tomllib.loads(p.read_text()))
KEYS = {"e_rms_cart_mm", "e_rms_joint_rad", "contour_err_max_mm", "tau_ratio_max", "saturated"}


def run_cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "pycontrol", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd)


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("runs")


def _summary(out_dir, scenario: Path) -> dict:
    folder = out_dir / scenario.stem
    if not (folder / "summary.json").exists():
        proc = run_cli("run", scenario, "--out", out_dir)
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert "Traceback" not in proc.stderr
    return json.loads((folder / "summary.json").read_text())


@pytest.mark.parametrize("scenario", SCENARIOS, ids=[s.stem for s in SCENARIOS])
def test_scenario_runs_and_its_summary_has_every_key(out_dir, scenario):
    summary = _summary(out_dir, scenario)
    assert summary["controllers"], scenario
    for name, metrics in summary["controllers"].items():
        assert KEYS <= set(metrics), (name, KEYS - set(metrics))
        assert metrics["e_rms_cart_mm"] >= 0 and metrics["tau_ratio_max"] > 0
        assert (out_dir / scenario.stem / f"{name}.csv").stat().st_size > 0
    for png in ("contour.png", "error.png", "torque.png"):
        assert (out_dir / scenario.stem / png).stat().st_size > 10_000


def test_same_scenario_twice_gives_identical_summary(out_dir, tmp_path):
    scenario = ROOT / "scenarios" / "fig10_high_speed.toml"  # trains two networks
    first = _summary(out_dir, scenario)
    proc = run_cli("run", scenario, "--out", tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    again = (tmp_path / scenario.stem / "summary.json").read_text()
    assert again == (out_dir / scenario.stem / "summary.json").read_text()
    assert json.loads(again) == first


def test_raw_corners_saturate_and_realizable_ones_do_not(out_dir):
    raw = _summary(out_dir, ROOT / "scenarios" / "fig7_corner_raw.toml")["controllers"]["nominal"]
    assert raw["saturated"] and raw["tau_ratio_max"] == pytest.approx(1.0)
    for name in ("fig7_corner", "fig7_corner_paper"):
        nominal = _summary(out_dir, ROOT / "scenarios" / f"{name}.toml")["controllers"]["nominal"]
        assert not nominal["saturated"] and nominal["tau_ratio_max"] < 1.0
        # eps_max = 2 mm: within eps_max + 0.01 mm of the sharp objective polyline
        assert nominal["contour_err_sharp_max_mm"] <= 2.0 + 0.01
        assert raw["contour_err_max_mm"] > 50 * nominal["contour_err_max_mm"]


def test_run_refuses_a_broken_file_before_running_anything(tmp_path):
    broken = ROOT / "tests" / "data" / "broken" / "unknown_key.toml"
    proc = run_cli("run", ROOT / "scenarios" / "fig7_corner.toml", broken, "--out", tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "path.radus" in proc.stderr
    assert not (tmp_path / "fig7_corner").exists()
