"""Every benchmark script runs: ``bench/<name>.py --quick --json PATH`` in a fresh process
(the package on PYTHONPATH, the run's shared cache from the environment) exits 0 and
writes its JSON with the keys below, strict JSON (no NaN), flagged as a quick run.

A quick run is a smoke run (small sizes, one repeat): its timings are not the benches'
figures and are not checked; what is checked is that the script still runs against the
package as it is (``bench/plant.py`` once imported a function that had been removed). A
bench script not listed in KEYS fails the test, so a new bench gets a quick mode too."""

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tools import shared_training

ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = sorted(p.stem for p in (ROOT / "bench").glob("*.py") if not p.name.startswith("_"))

#: The keys each bench's JSON must hold, and those of them that must be finite numbers.
KEYS = {
    "controller_fmu": ({"controllers", "step_us", "share_of_1ms"}, {"step_us", "share_of_1ms"}),
    "drive": ({"fmu_step_us", "us_per_hold", "fmpy_us_per_hold", "vs_fmu_step", "me_us_per_hold", "same_bits"},
              {"fmu_step_us", "us_per_hold", "fmpy_us_per_hold", "vs_fmu_step", "me_us_per_hold"}),
    "experiments": ({"scenario", "unit_s", "cold_s", "warm_s", "cold_units", "warm_units"},
                    {"unit_s", "cold_s", "warm_s", "cold_units", "warm_units"}),
    "fresh_clone": ({"debian_s", "first_install_s"}, {"debian_s", "first_install_s"}),
    "learning": ({"scenarios", "worst_vs_nominal", "median_gain_in_coverage", "off_coverage_gain_min", "identify_s_10k",
                  "design_s", "gnn_cost_vs_nominal", "floor_ratio_max", "logs", "logs_off_coverage_gain_min",
                  "logs_floor_ratio_max", "identify_logs_s", "identify_600k_s", "identify_600k_rss_mb", "unmodeled",
                  "unmodeled_inside_gain_min", "unmodeled_far_worst"},
                 {"worst_vs_nominal", "identify_s_10k", "design_s", "gnn_cost_vs_nominal", "floor_ratio_max",
                  "logs_floor_ratio_max", "identify_logs_s"}),
    "plant": ({"paths", "fmu_speedup_vs_scipy", "fmu_err_rad", "scipy_err_rad"},
              {"fmu_speedup_vs_scipy", "fmu_err_rad", "scipy_err_rad"}),
    "sweep": ({"points", "direct_s", "one_worker_s", "two_workers_s", "speedup_2v1", "overhead", "overhead_spread",
               "thousand_points", "points_per_s", "direct_points_per_s", "rss_growth"},
              {"direct_s", "one_worker_s", "two_workers_s", "speedup_2v1", "overhead", "overhead_spread", "points_per_s",
               "direct_points_per_s", "rss_growth"}),
    "table1": ({"table1", "fig9", "mismatch", "e_fc_max_mm", "ratio_min"}, {"e_fc_max_mm", "ratio_min"}),
    "training": ({"patterns", "t_backprop_s", "t_batch_to_backprop_loss_s", "batch_speedup", "loss_backprop",
                  "loss_batch"}, {"t_backprop_s", "batch_speedup", "loss_backprop", "loss_batch"}),
    "trajectory": ({"T_s", "solve_s", "T_opt_over_toppra", "T_opt_over_paper", "max_tau_ratio"},
                   {"T_opt_over_toppra", "T_opt_over_paper", "max_tau_ratio"}),
    "zmax": ({"best_ratio", "rows"}, {"best_ratio"}),
}


def _strict(text: str) -> dict:
    def refuse(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=refuse)


def test_every_bench_script_is_covered():
    assert SCRIPTS == sorted(KEYS), f"bench scripts {SCRIPTS}, quick-mode checks for {sorted(KEYS)}"


#: the benches whose quick runs train what tests train too (tests/tools.py: shared_training)
TRAINS_AS = {"learning": "mismatch", "table1": "table1_case3", "zmax": "table1_case1"}


@pytest.mark.slow
@pytest.mark.parametrize("name", [pytest.param(n, marks=shared_training(TRAINS_AS[n]) if n in TRAINS_AS else [])
                                  for n in SCRIPTS])
def test_bench_script_runs_in_quick_mode_and_writes_its_json(name, tmp_path):
    out = tmp_path / f"{name}.json"
    args = [sys.executable, str(ROOT / "bench" / f"{name}.py"), "--quick", "--json", str(out)]
    if name == "trajectory":
        args += ["--out", str(tmp_path)]  # its plot, not into the work tree
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep),
           "MPLBACKEND": "agg"}
    began = time.perf_counter()
    proc = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    seconds = time.perf_counter() - began
    print(f"bench/{name}.py --quick: {seconds:.1f} s")
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    assert proc.stdout.strip().splitlines()[-1].startswith(f"{name}: "), proc.stdout[-500:]  # its summary line
    data = _strict(out.read_text())
    keys, numbers = KEYS[name]
    assert data["bench"] == name and data["quick"] is True
    assert {"date", "commit", "unit_s"} <= set(data) and data["unit_s"] > 0  # what the benchmarks page shows
    assert keys <= set(data), keys - set(data)
    for key in numbers:
        assert isinstance(data[key], (int, float)) and math.isfinite(data[key]), (key, data[key])
    for key, (low, high) in BOUNDS.get(name, {}).items():
        assert low <= data[key] <= high, (key, data[key], (low, high))


#: Figures a quick run must reach, not only print: learning's on mismatch.toml (gnn never
#: worse than the nominal inverse, within 2x of the exact model's floor from teaching data).
BOUNDS = {"learning": {"worst_vs_nominal": (0.0, 1.05), "floor_ratio_max": (0.0, 2.0)}}


def test_the_benchmarks_page_is_the_rendering_of_what_the_benchmarks_wrote():
    """docs/benchmarks.md is bench/_page.py's rendering of docs/bench/*.json (a full run of
    every bench wrote one), so no figure on it is written by hand."""
    proc = subprocess.run([sys.executable, str(ROOT / "bench" / "_page.py"), "--check"], cwd=ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    names = {p.stem for p in (ROOT / "docs" / "bench").glob("*.json")}
    assert names == set(SCRIPTS), f"full runs written for {sorted(names)}, benches {SCRIPTS}"
