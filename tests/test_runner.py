"""Every scenario file runs end to end and leaves a complete summary (issue 5); runs are
reproducible; the Fig. 7 scenarios show what realizable trajectories are for."""

import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from tools import shared_training, shipped_run

ROOT = Path(__file__).resolve().parent.parent
#: the shipped scenario files (sweep files, with a [sweep] table, are tested in test_sweep.py)
SCENARIOS = sorted(p for p in (ROOT / "scenarios").glob("*.toml") if "sweep" not in tomllib.loads(p.read_text()))
KEYS = {"e_rms_cart_mm", "e_rms_joint_rad", "contour_err_max_mm", "tau_ratio_max", "saturated"}


def run_cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "pycontrol", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd)


@pytest.fixture()
def out_dir(shipped_runs):
    return shipped_runs


_summary = shipped_run


#: PNG size of each plot: ``pycontrol.experiment.report``'s figure sizes [in] at its 120 dpi;
#: the contour figure has one 4.2 x 4.0 in panel per controller run, three to a row.
DPI = 120


def _png_size(name: str, runs: int) -> tuple[int, int]:
    if name == "contour.png":
        cols = min(3, runs)
        return round(4.2 * cols * DPI), round(4.0 * math.ceil(runs / cols) * DPI)
    return {"error.png": (840, 432), "torque.png": (840, 600)}[name]


def _csv(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        head = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name.split("[")[0]: data[:, i] for i, name in enumerate(head)}


@pytest.mark.parametrize("scenario", [pytest.param(s, id=s.stem, marks=shared_training(s.stem)) for s in SCENARIOS])
def test_scenario_runs_and_its_summary_is_what_its_csv_and_plots_hold(out_dir, scenario):
    """Oracles: the paper's E_rms formula (section IV.3, docs/paper-notes.md#e-rms) and the
    torque use recomputed here with NumPy from each controller's saved CSV must equal the
    summary's (rel 1e-9: the CSV holds 17 significant digits); each plot decodes as a PNG
    (Pillow) of the size its figure is specified at."""
    from PIL import Image

    summary = _summary(out_dir, scenario)
    folder = out_dir / scenario.stem
    ran = {name: m for name, m in summary["controllers"].items() if "error" not in m}
    assert ran, summary["controllers"]
    tau_max = np.array(summary["tau_max"])
    for name, metrics in ran.items():
        assert KEYS <= set(metrics), (name, KEYS - set(metrics))
        c = _csv(folder / f"{name}.csv")
        n = c["t"].size
        cart = np.sqrt(np.sum((c["x_d"] - c["x"]) ** 2 + (c["y_d"] - c["y"]) ** 2) / (2 * n)) * 1e3
        joint = np.sqrt(np.sum((c["q1_d"] - c["q1"]) ** 2 + (c["q2_d"] - c["q2"]) ** 2) / (2 * n))
        use = np.array([np.abs(c["tau1"]).max(), np.abs(c["tau2"]).max()]) / tau_max
        assert metrics["e_rms_cart_mm"] == pytest.approx(cart, rel=1e-9), name
        assert metrics["e_rms_joint_rad"] == pytest.approx(joint, rel=1e-9), name
        assert metrics["tau_ratio"] == pytest.approx(use.tolist(), rel=1e-9), name
        assert metrics["saturated"] == bool(use.max() >= 1 - 1e-9), name
    for png in ("contour.png", "error.png", "torque.png"):
        with Image.open(folder / png) as image:
            assert image.format == "PNG", png
            assert image.size == _png_size(png, len(ran)), (png, image.size, len(ran))
            image.verify()


@pytest.mark.parametrize("scenario", [pytest.param(s, id=s.stem, marks=shared_training(s.stem)) for s in SCENARIOS])
def test_every_run_of_the_compiled_drive_is_the_fmpy_loops_to_the_bit(out_dir, scenario, fmu):
    """Oracle: fmpy's own calls in a Python loop (``engine="fmpy"``), the reference path the
    compiled loop replaced. Each controller's saved CSV holds the held commands it applied
    and the plant's response at 17 significant digits (exact doubles); the plant started at
    the CSV's first state. Re-driven through the fmpy loop over its first 2 s (the loop does
    the same at every hold; the rest would cost the suite 10 s), the response must be the
    same to the bit."""
    from pycontrol.plant import simulate

    summary = _summary(out_dir, scenario)
    if summary["plant"]["fmu_sha256"] != fmu.digest:
        pytest.skip(f"{scenario.stem}'s plant is another package's FMU")
    ran = [name for name, m in summary["controllers"].items() if "error" not in m]
    for name in ran:
        c = {k: v[:2001] for k, v in _csv(out_dir / scenario.stem / f"{name}.csv").items()}
        start = {"q1_0": c["q1"][0], "q2_0": c["q2"][0], "qd1_0": c["qd1"][0], "qd2_0": c["qd2"][0]}
        again = simulate(np.column_stack([c["u1"], c["u2"]]), t=c["t"], interface="CoSimulation", fmu=fmu,
                         params={**summary["plant"]["parameters"], **start}, engine="fmpy")
        for key, column in (("q", "q"), ("qd", "qd"), ("tau", "tau")):
            assert np.array_equal(getattr(again, key), np.column_stack([c[f"{column}1"], c[f"{column}2"]])), \
                (name, key)


def _exact_case(path: Path) -> str | None:
    """Why the exact-model check does not apply to a scenario file, or None if it does."""
    doc = tomllib.loads(path.read_text())
    if any(doc.get("plant", {}).get(k, 0.0) for k in ("mu_s1", "mu_s2")):
        return "its plant has a Stribeck term, which the nominal model has not: no exact parameters"
    if doc["timing"]["law"] == "raw":
        return "its raw trajectory asks for more than the motor torque by design (it saturates)"
    return None


EXACT = [s for s in SCENARIOS if _exact_case(s) is None]
#: The floor of the exact inverse [mm]: the nominal inverse given the plant's own parameters
#: (``[nominal] base = "plant"``, no overrides) leaves only what the 1 ms command hold, the
#: plant's integration and the Coulomb smoothing leave: measured 1.1e-6 mm (slow circles)
#: to 2.5e-4 mm (the pentagon's and Fig. 7's torque-limited corners) of contour error.
#: The floor is 1 um, 20 x below the smallest error the paper reports (0.0211 mm).
EXACT_FLOOR_MM = 1e-3


def test_the_exact_model_check_applies_to_all_but_the_stribeck_and_raw_scenarios():
    skipped = {s.stem: _exact_case(s) for s in SCENARIOS if s not in EXACT}
    for name, why in skipped.items():
        print(f"exact-model check does not apply to {name}: {why}")
    assert len(EXACT) == len(SCENARIOS) - 5 and len(EXACT) >= 16, (len(EXACT), skipped)


@pytest.mark.parametrize("scenario", EXACT, ids=[s.stem for s in EXACT])
def test_nominal_inverse_with_the_plants_own_parameters_tracks_within_the_floor(scenario, fmu):
    from pycontrol.experiment.runner import run_scenario
    from pycontrol.experiment.scenario import Nominal, load

    sc = load(scenario)  # its plant: its own package's FMU (the shipped one unless plant.modelica names another)
    sc = sc.model_copy(update={"nominal": Nominal(base="plant", modelica=sc.plant.modelica), "training": None,
                               "controllers": sc.controllers.model_copy(update={"compare": ["nominal"]})})
    run = run_scenario(sc, base_dir=scenario.parent, fmu=None if sc.plant.modelica else fmu).controllers["nominal"]
    m = run.metrics
    print(f"{scenario.stem}: exact inverse contour error max {m.contour_err_max_mm:.3g} mm, "
          f"E_rms {m.e_rms_cart_mm:.3g} mm")
    assert not run.saturated
    assert m.contour_err_max_mm <= EXACT_FLOOR_MM
    assert m.e_rms_cart_mm <= EXACT_FLOOR_MM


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


def test_the_csv_writer_writes_what_numpy_savetxt_writes_byte_for_byte(tmp_path):
    """Oracle: ``numpy.savetxt`` with the project's CSV convention (header line, commas,
    ``%.17g``), on a run's CSV columns (``_write_csv``) and on numbers at the edges of
    the format (signed zeros, NaN, infinities, the smallest subnormal, exponents of both
    signs, integers), over more rows than one chunk of the writer; and the held-input CSV
    (``time,u1,u2``)."""
    from types import SimpleNamespace

    from pycontrol.experiment.runner import _columns, _write_csv
    from pycontrol.plant import write_held_input_csv
    from pycontrol.plant.table import CSV_CHUNK_ROWS, write_number_csv

    def savetxt(path, columns):
        np.savetxt(path, np.column_stack(list(columns.values())), delimiter=",", header=",".join(columns),
                   comments="", fmt="%.17g")
        return path.read_bytes()

    rng = np.random.default_rng(5)
    n = CSV_CHUNK_ROWS + 3
    values = rng.standard_normal((n, 15)) * 10.0 ** rng.integers(-300, 300, (n, 15))
    values[:9, 0] = [0.0, -0.0, np.nan, np.inf, -np.inf, 5e-324, 1e16, 0.1, 123456789012345678.0]
    values[:, 1] = np.arange(n)
    values[:, 2] = np.arange(n) * 1e-3
    t, two = values[:, 2], values[:, :2]
    run = SimpleNamespace(desired=SimpleNamespace(q=values[:, 3:5], p=values[:, 5:7]),
                          result=SimpleNamespace(t=t, u=two, q=values[:, 7:9], qd=values[:, 9:11], tau=values[:, 11:13],
                                                 x=values[:, 13], y=values[:, 14]))
    assert _write_csv(run, tmp_path / "run.csv").read_bytes() == savetxt(tmp_path / "oracle.csv", _columns(run))
    one = {"only": values[:1, 0]}
    assert write_number_csv(tmp_path / "one.csv", one).read_bytes() == savetxt(tmp_path / "one_oracle.csv", one)
    held = write_held_input_csv(tmp_path / "held.csv", two, t=t).read_bytes()
    times, commands = np.repeat(t, 2)[1:-1], np.repeat(two[:-1], 2, axis=0)
    assert held == savetxt(tmp_path / "held_oracle.csv", {"time": times, "u1": commands[:, 0], "u2": commands[:, 1]})
