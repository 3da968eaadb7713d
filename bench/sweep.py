"""Sweeps on Dask: 2 workers against 1 on the same 16 points, and the sweep's per-point
overhead against calling the runner directly, side by side in one run.

Run from the repository root::

    .venv/bin/python bench/sweep.py [--repeats 2] [--quick] [--json PATH]

(``--quick``: 2 points, no warm-up, one repeat, for CI.)

The 16 points: Table 1's 2 cm circle in 10 s, viscous friction D1 = D2 over 4 levels
times 4 lap times (6 to 12 s), the model-based controllers taught data, MTD and nominal
inverse (no training: the work per point is the plant runs, the metrics and the files,
about a second or two per point). Each configuration starts its
:class:`distributed.LocalCluster` (one thread per worker process) and warms it up with a
4-point sweep first (imports, CasADi functions in every worker); the direct runner warms
up on one point. Timed:

* ``direct``: ``run_scenario`` + ``ScenarioResult.write`` for each point in this process
  (one BLAS thread, as in the workers);
* ``1 worker`` and ``2 workers``: :func:`pycontrol.experiment.sweep.run_sweep` on the
  started cluster, from its start (validated sweep in hand) to the last point's record
  written (``SweepResult.seconds["points"]``). What a sweep does once at its end, writing
  ``sweep.csv`` and drawing the plots (about 1-3 s for all 16 points), is printed beside
  it and not counted per point, nor is starting the cluster.

The configurations alternate (direct, 1, 2, direct, 1, 2, ...) and each keeps its fastest repeat, so a
burst of load from other users of the machine hits both alike. The load average is
printed before and after: on a shared 2-core machine, other processes take the second
core from the 2-worker run first. Last line:
``sweep: speedup_2v1=<t_1 / t_2> overhead=<t_1 / t_direct - 1>``.
"""

from __future__ import annotations

import argparse
import json
import os

# one thread per process, here as in the Dask workers (distributed sets these for them)
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pycontrol.cache import Cache  # noqa: E402
from pycontrol.experiment.runner import run_scenario  # noqa: E402
from pycontrol.experiment.sweep import dask_client, run_sweep  # noqa: E402
from pycontrol.experiment.sweep_spec import parse_sweep  # noqa: E402
from pycontrol.plant import Fmu, default_fmu  # noqa: E402

BASE = {"path": {"kind": "circle", "centre": [0.28, 0.12], "radius": 0.02},
        "timing": {"law": "fixed_period", "period": 10.0},
        "limits": {"tau_max": [3.0, 3.0]},
        "controllers": {"compare": ["taught", "mtd", "nominal"]}}


def _spec(periods: list[float], fmu_path: Path, levels=(0.008, 0.08, 0.8, 8.0)):
    sweep = {"grid": {"plant.D1": list(levels), "timing.period": periods},
             "together": {"plant.D2": "plant.D1"}}
    return parse_sweep({**BASE, "sweep": sweep}, source="bench", fmu=fmu_path)


def _load() -> str:
    return "load average " + " ".join(f"{v:.2f}" for v in os.getloadavg()) + f" on {os.cpu_count()} cores"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=2, help="timed runs per configuration (default: 2)")
    parser.add_argument("--quick", action="store_true", help="a smoke run: 2 points (D1 0.008 and 8, 1 s laps), "
                        "no warm-up, one repeat (timings not comparable)")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = parser.parse_args()
    fmu_path = default_fmu(Cache())
    if args.quick:
        args.repeats = 1
        spec, warm = _spec([1.0], fmu_path, levels=(0.008, 8.0)), None  # no warm-up
    else:
        spec = _spec([6.0, 8.0, 10.0, 12.0], fmu_path)
        warm = _spec([2.0], fmu_path)
    print(f"{len(spec.points)} points ({', '.join(spec.axes)}), controllers {BASE['controllers']['compare']}; "
          f"{_load()} before")
    work = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    best = {"direct": float("inf"), 1: float("inf"), 2: float("inf")}
    try:
        if warm is not None:
            with Fmu(fmu_path) as fmu:
                run_scenario(warm.points[0].scenario, fmu=fmu).write(work / "warm-direct")
        for repeat in range(args.repeats):
            with Fmu(fmu_path) as fmu:
                began = time.perf_counter()
                for point in spec.points:
                    run_scenario(point.scenario, fmu=fmu).write(work / f"direct-{repeat}" / point.name)
                seconds = time.perf_counter() - began
            best["direct"] = min(best["direct"], seconds)
            print(f"direct runner:    {seconds:7.2f} s (repeat {repeat + 1}; {_load()})")
            for workers in (1, 2):
                with dask_client(workers=workers) as client:
                    if warm is not None:
                        run_sweep(warm, out=work / f"warm-{workers}-{repeat}", fmu_path=fmu_path, client=client,
                                  progress=False)
                    result = run_sweep(spec, out=work / f"sweep-{workers}-{repeat}", fmu_path=fmu_path,
                                       client=client, progress=False)
                seconds = result.seconds["points"]
                best[workers] = min(best[workers], seconds)
                print(f"sweep, {workers} worker{'s' if workers > 1 else ' '}: {seconds:7.2f} s "
                      f"(repeat {repeat + 1}; then sweep.csv and plots {result.seconds['results']:.2f} s; {_load()})")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    t_direct = best["direct"]
    speedup, overhead = best[1] / best[2], best[1] / t_direct - 1
    print(f"fastest: direct {t_direct:.2f} s ({t_direct / len(spec.points):.2f} s per point), 1 worker "
          f"{best[1]:.2f} s, 2 workers {best[2]:.2f} s; {_load()} after")
    print(f"sweep: speedup_2v1={speedup:.3g} overhead={overhead:.3g}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({
            "bench": "sweep", "quick": args.quick, "points": len(spec.points), "repeats": args.repeats,
            "direct_s": t_direct, "one_worker_s": best[1], "two_workers_s": best[2], "speedup_2v1": speedup,
            "overhead": overhead, "load_average": list(os.getloadavg())}, indent=1))


if __name__ == "__main__":
    main()
