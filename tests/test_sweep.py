"""Sweeps (issue 11): sweep files validated point by point, runs on a real Dask cluster that
loses a worker mid-sweep, resume after an interruption, failing points recorded.

The oracle for the metrics is the runner called directly in this process on scenario
documents built here by hand (not by the sweep code); the oracle for "nothing recomputed"
is the file system (a resumed point's record keeps its inode and modification time); the
oracle for "trained once" is the scheduler's own transition log.
"""

import copy
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pycontrol.experiment.scenario import ScenarioError, parse
from pycontrol.experiment.sweep import read_sweep_csv
from pycontrol.experiment.sweep_spec import load_sweep, parse_sweep

ROOT = Path(__file__).resolve().parent.parent
DASK = Path(sys.executable).parent / "dask"

#: A cheap scenario: the 2 cm circle at Table 1's centre, model-based controllers only.
BASE = {"path": {"kind": "circle", "centre": [0.28, 0.12], "radius": 0.02},
        "timing": {"law": "fixed_period", "period": 1.0},
        "limits": {"tau_max": [3.0, 3.0]},
        "controllers": {"compare": ["nominal", "mtd"]}}
#: The learned controller and its short training (2 s on the training curve).
TRAINING = {"path": {"kind": "training_curve", "centre": [0.28, 0.12], "radius": 0.02, "harmonic": 2},
            "period": 2.0}


def _toml_value(value) -> str:
    if isinstance(value, dict):
        return "{ " + ", ".join(f'"{k}" = {_toml_value(v)}' for k, v in value.items()) + " }"
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return json.dumps(value)


def write_sweep(path: Path, document: dict) -> Path:
    """A sweep document as a TOML file (every table inline under its key)."""
    path.write_text("".join(f"{key} = {_toml_value(value)}\n" for key, value in document.items()))
    return path


def run_cli(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "pycontrol", *map(str, args)], capture_output=True, text=True,
                          **kwargs)


def by_point_and_controller(rows):
    return {(r["point"], r["controller"]): r for r in rows}


def reference_metrics(documents: dict, fmu, cache) -> dict:
    """(point, controller) -> the runner's metrics for hand-built scenario documents."""
    from pycontrol.experiment.runner import run_scenario

    out = {}
    for point, document in documents.items():
        result = run_scenario(parse(document, source=point), fmu=fmu, cache=cache)
        for name, metrics in result.summary()["controllers"].items():
            out[(point, name)] = metrics
    return out


def assert_same_metrics(rows, reference):
    got = by_point_and_controller(rows)
    assert set(got) == set(reference)
    for key, metrics in reference.items():
        assert got[key]["status"] == "ok", (key, got[key]["status"])
        for name in ("e_rms_cart_mm", "contour_err_max_mm", "tau_ratio_max"):
            assert math.isclose(float(got[key][name]), metrics[name], rel_tol=1e-9, abs_tol=0.0), \
                (key, name, got[key][name], metrics[name])


# --- sweep files ------------------------------------------------------------------------

def test_shipped_friction_sweep_is_fig9_on_a_4x4_log_grid(fmu_path):
    spec = load_sweep("sweep_friction", fmu=fmu_path)
    assert spec.axes == ("plant.D1", "plant.mu1") and spec.grid_shape == (4, 4)
    d_levels = sorted({p.values["plant.D1"] for p in spec.points})
    mu_levels = sorted({p.values["plant.mu1"] for p in spec.points})
    assert d_levels == [0.008, 0.08, 0.8, 8.0] and mu_levels == [0.0008, 0.008, 0.08, 0.8]
    for point in spec.points:
        plant = point.scenario.plant.parameters
        assert plant["D1"] == plant["D2"] == point.values["plant.D1"]
        assert plant["mu1"] == plant["mu2"] == point.values["plant.mu1"]
    assert spec.points[0].scenario.controllers.compare == ["nominal", "mtd", "gnn_nfc", "gnn_fc", "gnn"]


def test_shipped_thousand_sweep_is_a_seeded_latin_hypercube_of_cheap_points(fmu_path):
    spec = load_sweep("sweep_thousand", fmu=fmu_path)
    assert len(spec.points) >= 1000 and spec.sweep.sample.method == "latin_hypercube"
    assert spec.sweep.point_files == "summary"
    assert set(spec.axes) == {"plant.D1", "plant.mu1", "plant.m1", "plant.m2", "timing.period"}
    assert {tuple(p.scenario.controllers.compare) for p in spec.points} == {("nominal", "mtd")}
    periods = sorted(p.values["timing.period"] for p in spec.points)
    assert 0.5 <= periods[0] and periods[-1] <= 1.5  # short motions
    # a Latin hypercube: one point in each of the 1000 strata of every parameter (the lap time's here)
    assert sorted(int((t - 0.5) / 1.0 * len(periods)) for t in periods) == list(range(len(periods)))


def test_points_are_the_product_of_the_axes_with_followers_and_indexed_keys(fmu_path):
    document = {**BASE, "sweep": {"grid": {"timing.period": [1.0, 2.0], "path.centre[1]": [0.1, 0.12, 0.14]},
                                  "together": {"nominal.parameters.mu1": "timing.period"}}}
    spec = parse_sweep(document, fmu=fmu_path)
    assert [p.name for p in spec.points] == [f"p{i:03d}" for i in range(6)]
    expected = [(t, y) for t in (1.0, 2.0) for y in (0.1, 0.12, 0.14)]
    assert [(p.scenario.timing.period, p.scenario.path.centre[1]) for p in spec.points] == expected
    assert all(p.scenario.path.centre[0] == 0.28 for p in spec.points)
    assert [p.scenario.nominal.parameters["mu1"] for p in spec.points] == [t for t, _ in expected]
    assert spec.parameters == ("timing.period", "path.centre[1]", "nominal.parameters.mu1")


@pytest.mark.parametrize("method", ["latin_hypercube", "random"])
def test_samples_are_seeded_inside_their_ranges_and_a_hypercube_is_stratified(fmu_path, method):
    ranges = {"plant.m2": {"low": 0.5, "high": 2.0}, "plant.D1": {"low": 0.001, "high": 10.0, "scale": "log"}}
    document = {**BASE, "sweep": {"sample": {"method": method, "count": 8, "seed": 3, "ranges": ranges}}}
    first, again = parse_sweep(document, fmu=fmu_path), parse_sweep(copy.deepcopy(document), fmu=fmu_path)
    m2 = np.array([p.values["plant.m2"] for p in first.points])
    d1 = np.array([p.values["plant.D1"] for p in first.points])
    assert [p.values for p in first.points] == [p.values for p in again.points]
    assert np.all((0.5 <= m2) & (m2 <= 2.0)) and np.all((0.001 <= d1) & (d1 <= 10.0))
    if method == "latin_hypercube":  # one point in each of 8 equal strata, of the value or its log
        assert sorted(np.floor((m2 - 0.5) / 1.5 * 8).astype(int)) == list(range(8))
        assert sorted(np.floor(np.log(d1 / 0.001) / np.log(1e4) * 8).astype(int)) == list(range(8))
    other = copy.deepcopy(document)
    other["sweep"]["sample"]["seed"] = 4
    assert [p.values for p in parse_sweep(other, fmu=fmu_path).points] != [p.values for p in first.points]


#: sweep table -> fragments of the problems it must produce (key named, every problem at once)
BAD_SWEEPS = {
    "schema": ({"grid": {"plant.D1": {"low": 1.0, "high": 2.0, "count": 1, "scal": "log"}},
                "sample": {"method": "sobol", "count": 4, "ranges": {"plant.m2": {"low": 1.0, "high": 2.0}}},
                "colour": 1},
               ['sweep.grid."plant.D1".count = 1: Input should be greater than or equal to 2',
                'sweep.grid."plant.D1".scal: unknown key (did you mean \'scale\'?)',
                "sweep.sample.method = 'sobol'", "sweep.colour: unknown key"]),
    "names": ({"grid": {"plant.D1": [1.0, 1.0], "timing.period.x": [1.0], "sweep.x": [1.0],
                        "path.centre[2]": [0.1]},
               "together": {"plant.D2": "plant.D9", "plant.D1": "plant.mu1"}},
              ['sweep.grid."plant.D1": repeated values 1.0', 'sweep.grid."timing.period.x": timing.period is not a table',
               "sweep.grid.\"sweep.x\": 'sweep' is not a scenario table", 'sweep.grid."path.centre[2]": path.centre has '
               'no element 2', "sweep.together.\"plant.D2\" = 'plant.D9': not a swept parameter",
               'sweep.together."plant.D1": it is swept itself']),
    "points": ({"grid": {"plant.D1": [0.008, -8.0], "path.radius": [0.02, 0.4], "plant.D3": [1.0]}},
               ["points p000, p001, p002, p003 (4 of 4): plant.D3: unknown FMU parameter",
                "points p001, p003 (2 of 4): path: path point",
                "points p002, p003 (2 of 4): plant.D1 = -8.0: expected a number >= 0"]),
}


@pytest.mark.parametrize("case", sorted(BAD_SWEEPS))
def test_bad_sweep_files_name_file_key_and_point(tmp_path, fmu_path, case):
    table, fragments = BAD_SWEEPS[case]
    path = write_sweep(tmp_path / f"{case}.toml", {**BASE, "sweep": table})
    with pytest.raises(ScenarioError) as info:
        load_sweep(path, fmu=fmu_path)
    text = "\n".join(info.value.problems)
    assert all(p.startswith(str(path)) for p in info.value.problems), text
    for fragment in fragments:
        assert fragment in text, (fragment, text)
    proc = run_cli("validate", path, "--fmu", fmu_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and fragments[0] in proc.stderr


def test_a_sweep_file_is_not_run_as_a_scenario(fmu_path):
    proc = run_cli("run", "sweep_friction", "--out", "unused", "--fmu", fmu_path)
    assert proc.returncode == 2 and "run it with `pycontrol sweep`" in proc.stderr


def test_heat_map_cells_are_the_metrics_of_their_points(fmu_path):
    from pycontrol.experiment.sweep import sweep_rows
    from pycontrol.experiment.sweep_plots import sweep_figures

    document = {**BASE, "sweep": {"grid": {"plant.D1": [0.1, 1.0, 10.0], "timing.period": [1.0, 2.0]}}}
    spec = parse_sweep(document, fmu=fmu_path)
    value = {p.name: {"nominal": 10.0 ** -(i + 1), "mtd": 2.0 * (i + 1)} for i, p in enumerate(spec.points)}
    records = {p.name: {"error": None, "controllers": ["nominal", "mtd"],
                        "summary": {"controllers": {c: {"e_rms_cart_mm": v, "contour_err_max_mm": v,
                                                        "tau_ratio_max": 0.5} for c, v in value[p.name].items()}}}
               for p in spec.points}
    records["p004"]["summary"]["controllers"]["mtd"] = {"error": "boom"}
    figure = sweep_figures(spec, sweep_rows(spec, records))["e_rms_cart_mm"]
    nominal, mtd = (ax.images[0].get_array() for ax in figure.axes if ax.images)
    # image rows: timing.period (second axis) upwards; columns: plant.D1
    assert np.allclose(nominal, [[1e-1, 1e-3, 1e-5], [1e-2, 1e-4, 1e-6]])
    assert np.allclose(np.ma.filled(mtd, np.nan), [[2.0, 6.0, np.nan], [4.0, 8.0, 12.0]], equal_nan=True)


# --- runs -------------------------------------------------------------------------------

@pytest.fixture
def cli_processes():
    """Start CLI or Dask processes in their own process group; every group still alive is
    killed at the end, whatever happened."""
    started = []

    def start(args, **kwargs):
        proc = subprocess.Popen([str(a) for a in args], start_new_session=True, **kwargs)
        started.append(proc)
        return proc

    yield start
    for proc in started:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)


def _wait_for(condition, *, timeout: float, what: str, poll: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.fixture
def dask_cluster(tmp_path, cli_processes):
    """A `dask scheduler` and two `dask worker` processes (no nanny: a killed worker stays
    dead) on 127.0.0.1. Returns (address, {worker name: process})."""
    scheduler_file = tmp_path / "scheduler.json"
    log = open(tmp_path / "dask.log", "w")
    cli_processes([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                   "--scheduler-file", scheduler_file], stdout=log, stderr=log)
    _wait_for(scheduler_file.exists, timeout=60, what="the scheduler file")
    address = _wait_for(lambda: json.loads(scheduler_file.read_text() or "{}").get("address"), timeout=30,
                        what="the scheduler address")
    workers = {name: cli_processes([DASK, "worker", "--scheduler-file", scheduler_file, "--name", name,
                                    "--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"],
                                   stdout=log, stderr=log)
               for name in ("w1", "w2")}
    yield address, workers
    log.close()


def _run_on_cluster(address, path: Path, out: Path, fmu_path, cli_processes, *, during=None):
    """``pycontrol sweep PATH --scheduler ADDRESS``; ``during(client, names)`` is called
    while it runs. Returns the names of the training tasks the scheduler saw finish."""
    from distributed import Client

    with Client(address, timeout="30s") as client:
        client.wait_for_workers(2, timeout=60)
        names = {addr: info["name"] for addr, info in client.scheduler_info()["workers"].items()}
        sweep = cli_processes([sys.executable, "-m", "pycontrol", "sweep", path, "--out", out, "--scheduler", address,
                               "--no-cache", "--fmu", fmu_path], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        if during is not None:
            during(client, names)
        _, stderr = sweep.communicate(timeout=900)
        assert sweep.returncode == 0, stderr.decode()[-3000:]
        return client, client.run_on_scheduler(lambda dask_scheduler: sorted(
            {str(t.key) for t in dask_scheduler.transition_log
             if str(t.key).startswith("train-") and t.finish == "memory"}))


def test_a_worker_killed_mid_sweep_costs_a_retry_and_changes_nothing(tmp_path, fmu, fmu_path, cache, dask_cluster,
                                                                     cli_processes):
    address, workers = dask_cluster
    document = {**BASE, "sweep": {"grid": {"timing.period": [1.0, 1.5, 2.0], "path.radius": [0.01, 0.02]}}}
    path, out = write_sweep(tmp_path / "speeds.toml", document), tmp_path / "cluster"
    killed = []

    def kill_a_worker_running_a_point(client, names):
        def busy():
            for addr, keys in client.processing().items():
                if any(str(k).startswith("point-") for k in keys):
                    return names[addr]
            return None

        victim = _wait_for(busy, timeout=300, what="a worker running a point")
        workers[victim].kill()
        workers[victim].wait(timeout=30)
        killed.append(victim)

    client, _ = _run_on_cluster(address, path, out, fmu_path, cli_processes, during=kill_a_worker_running_a_point)
    assert killed and workers[killed[0]].returncode == -signal.SIGKILL
    rows = read_sweep_csv(out / "sweep.csv")
    documents = {}
    for i, (period, radius) in enumerate((t, r) for t in (1.0, 1.5, 2.0) for r in (0.01, 0.02)):
        doc = copy.deepcopy(BASE)
        doc["timing"]["period"], doc["path"]["radius"] = period, radius
        documents[f"p{i:03d}"] = doc
        assert {(float(r["timing.period"]), float(r["path.radius"])) for r in rows if r["point"] == f"p{i:03d}"} \
            == {(period, radius)}
    assert_same_metrics(rows, reference_metrics(documents, fmu, cache))
    assert all((out / "points" / p / "nominal.csv").is_file() for p in documents)


def test_points_sharing_a_training_train_it_once_on_the_cluster(tmp_path, fmu, fmu_path, cache, dask_cluster,
                                                                cli_processes):
    address, _ = dask_cluster
    # two test speeds, one training (it does not depend on the test path); a short one
    training = {"path": {**TRAINING["path"], "radius": 0.01}, "period": 0.5}
    document = {**BASE, "controllers": {"compare": ["gnn_nfc"]}, "training": training,
                "sweep": {"grid": {"timing.period": [1.0, 1.5]}}}
    path, out = write_sweep(tmp_path / "shared.toml", document), tmp_path / "cluster"
    _, trained = _run_on_cluster(address, path, out, fmu_path, cli_processes)
    assert len(trained) == 1 and trained[0].startswith("train-gnn_nfc-"), trained
    documents = {}
    for i, period in enumerate((1.0, 1.5)):
        doc = copy.deepcopy({k: v for k, v in document.items() if k != "sweep"})
        doc["timing"]["period"] = period
        documents[f"p{i:03d}"] = doc
    # trained again here, in this process (the sweep kept nothing in this cache: --no-cache)
    assert_same_metrics(read_sweep_csv(out / "sweep.csv"), reference_metrics(documents, fmu, cache))
    first, second = ((out / "points" / p / "networks" / "gnn_nfc.json").read_text() for p in documents)
    assert first == second


#: ``python -c`` program: the pycontrol command with Python's default SIGINT handler.
INTERRUPTIBLE = ("import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
                 "sys.argv[0] = 'pycontrol'; runpy.run_module('pycontrol', run_name='__main__')")


def _records(out: Path) -> dict:
    return {p.parent.name: p.stat() for p in (out / "points").glob("*/point.json")}


def test_resume_after_an_interruption_computes_only_the_missing_points(tmp_path, fmu, fmu_path, cache,
                                                                       cli_processes):
    document = {**BASE, "sweep": {"grid": {"plant.D1": [0.008, 8.0], "timing.period": [1.0, 2.0]},
                                  "together": {"plant.D2": "plant.D1"}}}
    path = write_sweep(tmp_path / "friction.toml", document)
    out = tmp_path / "out"
    args = [sys.executable, "-m", "pycontrol", "sweep", path, "--out", out, "--jobs", "1", "--fmu", fmu_path]
    # Ctrl-C as at a terminal: Python's own SIGINT handler, even when this test runs where
    # SIGINT is ignored and the child inherits that (a shell's background job: there Python
    # leaves it ignored, as a background command should)
    first = cli_processes([sys.executable, "-c", INTERRUPTIBLE, *args[3:]], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE)
    _wait_for(lambda: _records(out), timeout=300, what="the first point")
    first.send_signal(signal.SIGINT)
    _, stderr = first.communicate(timeout=120)
    assert first.returncode == 130, stderr.decode()[-2000:]
    assert "interrupted" in stderr.decode() and "Traceback" not in stderr.decode()
    done = _records(out)
    assert 1 <= len(done) < 4, sorted(done)
    # sweep.csv grows as points finish: the rows of the points done, none of the others
    assert {r["point"] for r in read_sweep_csv(out / "sweep.csv")} == set(done)
    proc = run_cli(*args[3:])
    assert proc.returncode == 2 and "--resume" in proc.stderr  # a folder with points is not overwritten
    proc = run_cli(*args[3:], "--resume")
    assert proc.returncode == 0, proc.stderr[-3000:]
    after = _records(out)
    assert sorted(after) == [f"p{i:03d}" for i in range(4)]
    for name, stat in done.items():  # the points done before were not written again
        assert (after[name].st_ino, after[name].st_mtime_ns) == (stat.st_ino, stat.st_mtime_ns), name
    assert f"{4 - len(done)} computed, {len(done)} resumed" in proc.stdout
    documents = {}
    for i, (d, period) in enumerate((d, t) for d in (0.008, 8.0) for t in (1.0, 2.0)):
        doc = copy.deepcopy(BASE)
        doc["plant"], doc["timing"]["period"] = {"D1": d, "D2": d}, period
        documents[f"p{i:03d}"] = doc
    assert_same_metrics(read_sweep_csv(out / "sweep.csv"), reference_metrics(documents, fmu, cache))
    for png in ("e_rms_cart_mm.png", "contour_err_max_mm.png"):
        assert (out / png).stat().st_size > 10_000


def test_a_failing_point_is_recorded_and_the_others_go_on(tmp_path, fmu_path):
    # the paper's time law cannot move the arm where Coulomb friction exceeds the torque limits
    document = {**BASE, "timing": {"law": "paper"}, "controllers": {"compare": ["nominal"]},
                "sweep": {"grid": {"plant.mu1": [0.0008, 5.0]}, "together": {"plant.mu2": "plant.mu1"}}}
    path = write_sweep(tmp_path / "stuck.toml", document)
    out = tmp_path / "out"
    proc = run_cli("sweep", path, "--out", out, "--jobs", "1", "--fmu", fmu_path)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert "1 with failures (p001)" in proc.stdout
    rows = by_point_and_controller(read_sweep_csv(out / "sweep.csv"))
    assert rows[("p000", "nominal")]["status"] == "ok" and float(rows[("p000", "nominal")]["e_rms_cart_mm"]) > 0
    failed = rows[("p001", "nominal")]
    assert "admit no motion" in failed["status"] and failed["e_rms_cart_mm"] == ""
    record = json.loads((out / "points" / "p001" / "point.json").read_text())
    assert "admit no motion" in record["error"] and record["values"] == {"plant.mu1": 5.0, "plant.mu2": 5.0}
    assert (out / "points" / "p000" / "nominal.csv").is_file()


def test_the_files_a_scenario_names_reach_the_workers(tmp_path, fmu_path):
    """No shared folder: a CSV contour next to the sweep file is shipped with its points."""
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "triangle.csv").write_text("x,y\n0.30,0.15\n0.32,0.15\n0.31,0.17\n0.30,0.15\n")
    document = {"path": {"kind": "csv", "file": "data/triangle.csv", "corner": {"eps_max": 0.0005}},
                "timing": {"law": "paper"}, "limits": {"tau_max": [2.0, 1.0]},
                "controllers": {"compare": ["nominal"]}, "sweep": {"grid": {"limits.v_s": [0.05, 0.1]}}}
    path = write_sweep(tmp_path / "triangle.toml", document)
    work = tmp_path / "elsewhere"  # the CLI runs from another folder
    work.mkdir()
    proc = run_cli("sweep", path, "--out", tmp_path / "out", "--jobs", "1", "--fmu", fmu_path, cwd=work)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = read_sweep_csv(tmp_path / "out" / "sweep.csv")
    assert [r["status"] for r in rows] == ["ok", "ok"]
    durations = [json.loads((tmp_path / "out" / "points" / p / "summary.json").read_text())["duration_s"]
                 for p in ("p000", "p001")]
    assert durations[0] > 1.5 * durations[1]  # half the speed along the same contour
    document["path"]["file"] = "../outside.csv"
    (tmp_path.parent / "outside.csv").write_text((tmp_path / "data" / "triangle.csv").read_text())
    proc = run_cli("sweep", write_sweep(tmp_path / "outside.toml", document), "--out", tmp_path / "out2",
                   "--jobs", "1", "--fmu", fmu_path)
    assert proc.returncode == 2 and "below the sweep file's folder" in proc.stderr and "Traceback" not in proc.stderr


def test_local_cluster_workers_keep_glibcs_dynamic_mmap_threshold(monkeypatch):
    """Dask's nanny sets MALLOC_TRIM_THRESHOLD_ in its workers, which turns off glibc's
    dynamic mmap threshold (every NumPy array above 128 KiB then mapped and faulted in
    afresh); the local cluster's workers go without it, one BLAS thread each."""
    from pycontrol.experiment.sweep import dask_client

    def environment():  # nested: Dask ships it by value (the workers cannot import this module)
        import os

        return {name: os.environ.get(name) for name in ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS")}

    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    with dask_client(workers=1) as client:
        seen = list(client.run(environment).values())
    assert seen == [{"MALLOC_TRIM_THRESHOLD_": None, "OMP_NUM_THREADS": "1"}]


def test_a_local_cluster_takes_no_well_known_port():
    """The local cluster's scheduler serves HTTP (health and metrics; no dashboard) on a free
    loopback port, not Dask's dashboard port 8787: two sweeps at once, or a user's own Dask
    dashboard, neither collide nor warn "Port 8787 is already in use". 8787 is held here for
    the test (if something else holds it already, that is the same case)."""
    import socket
    import warnings

    from pycontrol.experiment.sweep import dask_client

    holder = socket.socket()
    try:
        holder.bind(("127.0.0.1", 8787))
        holder.listen()
    except OSError:
        pass  # taken already: the collision this test is about
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with dask_client(workers=1) as client:
                port = client.scheduler_info()["services"]["dashboard"]  # Dask's name for the HTTP server
    finally:
        holder.close()
    assert port != 8787
    assert not [w for w in caught if "already in use" in str(w.message)], [str(w.message) for w in caught]


def test_a_sweep_killed_after_k_points_resumes_computing_only_the_missing_ones(tmp_path, fmu_path, cli_processes):
    """The client SIGKILLed (its local cluster with it) once sweep.csv holds k points: the
    CSV on disk has exactly the rows of the points recorded; ``--resume`` computes as many
    points as are missing (the oracle: the count), and the final sweep.csv is byte for byte
    an uninterrupted run's."""
    ranges = {"plant.D1": {"low": 0.008, "high": 8.0, "scale": "log"}, "plant.m2": {"low": 0.5, "high": 2.0},
              "timing.period": {"low": 0.5, "high": 1.0}}
    document = {**BASE, "sweep": {"point_files": "summary",
                                  "sample": {"method": "latin_hypercube", "count": 12, "seed": 5, "ranges": ranges}}}
    path = write_sweep(tmp_path / "cube.toml", document)
    whole, out, k = tmp_path / "whole", tmp_path / "out", 3
    proc = run_cli("sweep", path, "--out", whole, "--jobs", "1", "--fmu", fmu_path)
    assert proc.returncode == 0 and "12 computed, 0 resumed" in proc.stdout, proc.stderr[-3000:]
    assert sorted(p.name for p in (whole / "points" / "p000").iterdir()) == ["point.json", "summary.json"]

    def points_in_csv():
        try:
            return {r["point"] for r in read_sweep_csv(out / "sweep.csv") if r["status"]}
        except (OSError, KeyError):
            return set()

    first = cli_processes([sys.executable, "-m", "pycontrol", "sweep", path, "--out", out, "--jobs", "1",
                           "--fmu", fmu_path], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for(lambda: len(points_in_csv()) >= k, timeout=300, what=f"{k} points in sweep.csv", poll=0.01)
    os.killpg(first.pid, signal.SIGKILL)
    first.wait(timeout=30)
    recorded = set(_records(out))
    missing = 12 - len(recorded)
    assert k <= len(recorded) and missing > 0, sorted(recorded)
    assert points_in_csv() <= recorded and len(points_in_csv()) >= k
    proc = run_cli("sweep", path, "--out", out, "--jobs", "1", "--fmu", fmu_path, "--resume")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"12 points ({missing} computed, {12 - missing} resumed)" in proc.stdout, proc.stdout
    assert (out / "sweep.csv").read_bytes() == (whole / "sweep.csv").read_bytes()


def test_progress_bar_shows_rate_and_time_left():
    import io

    from pycontrol.experiment.sweep import _progress, _rate

    stream = io.StringIO()
    with _progress(10, 2, True, file=stream) as bar:
        time.sleep(0.6)
        bar.update(4)
        bar.refresh()
    text = stream.getvalue()
    assert "6/10 [" in text and "point/s]" in text and "<00:0" in text, text
    assert _rate(4, 6, 10, 2.0) == " (6/10, 2 points/s, 2 s left)"


def test_cheap_points_go_several_to_a_task_sized_by_their_cost():
    from pycontrol.experiment.sweep import TASK_SECONDS, batch_size

    assert batch_size(TASK_SECONDS / 10, remaining=1000, workers=2) == 10
    assert batch_size(0.0, remaining=1000, workers=2) == 250  # never fewer than two tasks per worker
    assert batch_size(TASK_SECONDS / 10, remaining=12, workers=2) == 3
    assert batch_size(5 * TASK_SECONDS, remaining=1000, workers=2) == 1


def test_the_fmu_is_set_up_once_per_worker_and_cheap_points_share_tasks(tmp_path, fmu_path):
    """A worker plugin writes the FMU once per worker; each worker instantiates it once for
    all the points of two sweeps; 12 cheap points on one worker make fewer than 12 tasks
    (the scheduler's transition log is the oracle), and the results are the same."""
    from distributed import get_task_stream

    from pycontrol.experiment.sweep import dask_client, run_sweep
    from pycontrol.experiment.sweep_tasks import worker_state

    ranges = {"plant.D1": {"low": 0.008, "high": 8.0, "scale": "log"}, "timing.period": {"low": 0.5, "high": 1.0}}
    document = {**BASE, "sweep": {"point_files": "summary",
                                  "sample": {"method": "latin_hypercube", "count": 12, "seed": 2, "ranges": ranges}}}
    spec = parse_sweep(document, fmu=fmu_path)
    with dask_client(workers=1) as client:
        with get_task_stream(client) as stream:
            first = run_sweep(spec, out=tmp_path / "a", fmu_path=fmu_path, client=client, progress=False)
        second = run_sweep(spec, out=tmp_path / "b", fmu_path=fmu_path, client=client, progress=False)
        states = list(client.run(worker_state).values())
    assert len(states) == 1 and states[0]["opened"] == 1 and len(states[0]["fmus"]) == 1, states
    tasks = {t["key"] for t in stream.data if str(t["key"]).startswith("point-")}
    assert 2 <= len(tasks) < 12, sorted(tasks)  # the first point alone (its cost sizes the rest), then groups
    assert len(first.computed) == len(second.computed) == 12 and not first.failed
    assert (tmp_path / "a" / "sweep.csv").read_bytes() == (tmp_path / "b" / "sweep.csv").read_bytes()
