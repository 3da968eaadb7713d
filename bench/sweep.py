"""Sweeps on Dask: the per-point cost beyond the runner's own work, 2 workers against 1,
and a thousand points on the local cluster beside the direct runner.

Run from the repository root::

    .venv/bin/python bench/sweep.py [--repeats 5] [--quick] [--json PATH]

(``--quick``: a smoke run, 2 + 8 points, one repeat, no warm-up, for CI; its figures mean nothing.)

The points are the shipped ``sweep_thousand`` sweep's (``scenarios/sweep_thousand.toml``):
nominal inverse and MTD, no training, on the 2 cm circle in 0.5-1.5 s, over a Latin
hypercube of friction, masses and lap time; each point writes ``summary.json`` alone
(``point_files = "summary"``), about 0.1 s of work per point.

1. **Overhead and speedup**, on the first 64 points, in ``--repeats`` rounds; each round
   runs, alternating, ``direct`` (``run_scenario`` and the summary's file for each point in
   this process, one BLAS thread, as in the workers), ``1 worker`` and ``2 workers``
   (:func:`pycontrol.experiment.sweep.run_sweep` on a :class:`distributed.LocalCluster`
   started and warmed up before the round: ``t_1``, ``t_2``, its time from the start, validated sweep in
   hand, to the last point's record, ``SweepResult.seconds["points"]``). The overhead is
   what a Dask point costs beyond the runner's own work, relative to it, measured within
   the 1-worker run itself: ``overhead = t_1 / t_runner - 1``, ``t_runner`` the runner's
   own work (running the points and writing their files) as timed inside the tasks on the
   worker (``SweepResult.seconds["runner"]``); everything else (scheduling, transfers,
   the task's set-up, the client's records and ``sweep.csv``) is overhead. Within one run,
   so a burst of load from other users of the machine slows both alike. Beside it, per
   round, the same against the direct runner of that round (``t_1 / t_direct - 1``: also
   what a worker process does slower than this one, but across runs minutes apart), Dask's
   task stream (``get_task_stream``: the time inside tasks against the wall time) and the
   worker's CPU time against the wall time. Printed: the medians over the rounds of the
   overhead and of ``t_1 / t_2``, and ``overhead_spread``, the overhead's max - min.
2. **A thousand points**: all of ``sweep_thousand`` on a 2-worker local cluster (its
   throughput ``points_per_s``, from the first point submitted to the last recorded) and,
   for the same points, the direct runner's. While the cluster runs, the workers' RSS is
   sampled (``psutil`` in each worker, by ``Client.run``) against the points done (the rows
   of ``sweep.csv``, which grows as points finish): ``rss_growth`` is the growth of the
   workers' summed RSS from point 100 to the end, relative to it.

Last line: ``sweep: speedup_2v1=<s> overhead=<o> overhead_spread=<d> points_per_s=<r>
rss_growth=<g>``. The load average is printed before and after: on a shared 2-core
machine, other processes take the second core from the 2-worker run first.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os

# one thread per process, here as in the Dask workers (distributed sets these for them)
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
import shutil
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))  # _record

import _record  # noqa: E402
from pycontrol.cache import Cache  # noqa: E402
from pycontrol.experiment.runner import run_scenario  # noqa: E402
from pycontrol.experiment.sweep import dask_client, run_sweep  # noqa: E402
from pycontrol.experiment.sweep_spec import load_sweep  # noqa: E402
from pycontrol.plant import Fmu, default_fmu  # noqa: E402


def _load() -> str:
    return "load average " + " ".join(f"{v:.2f}" for v in os.getloadavg()) + f" on {os.cpu_count()} cores"


def _subset(spec, points):
    return dataclasses.replace(spec, points=tuple(points))


def _direct(spec, fmu_path: Path, out: Path) -> float:
    """The runner alone, point after point, writing what a point of the sweep writes."""
    with Fmu(fmu_path) as fmu:
        began = time.perf_counter()
        for point in spec.points:
            result = run_scenario(point.scenario, fmu=fmu)
            folder = out / point.name
            folder.mkdir(parents=True, exist_ok=True)
            (folder / "summary.json").write_text(json.dumps(result.summary(), indent=1, sort_keys=True) + "\n")
        return time.perf_counter() - began


def _worker_cpu() -> tuple[float, float]:
    """(CPU seconds, wall seconds) of this worker process since it started (run on the workers)."""
    import psutil

    process = psutil.Process()
    times = process.cpu_times()
    return times.user + times.system, time.time() - process.create_time()


def _worker_rss() -> int:
    import psutil

    return psutil.Process().memory_info().rss


def _sweep_on(client, spec, fmu_path: Path, out: Path, *, stream: bool = False):
    """run_sweep on a started client; with ``stream`` also the task stream's time inside
    tasks. Returns (result, time inside tasks or None, the workers' CPU time over the run)."""
    from distributed import get_task_stream

    cpu_before = client.run(_worker_cpu)
    if stream:
        with get_task_stream(client) as ts:
            result = run_sweep(spec, out=out, fmu_path=fmu_path, client=client, progress=False)
        inside = sum(s["stop"] - s["start"] for task in ts.data for s in task["startstops"]
                     if s["action"] == "compute")
    else:
        result, inside = run_sweep(spec, out=out, fmu_path=fmu_path, client=client, progress=False), None
    cpu_after = client.run(_worker_cpu)
    cpu = sum(cpu_after[w][0] - cpu_before[w][0] for w in cpu_after if w in cpu_before)
    return result, inside, cpu


def _thousand_on_cluster(spec, fmu_path: Path, out: Path, workers: int, mark: int, *, warm_up: bool = True):
    """The whole sweep on a local cluster; returns (seconds, RSS at point ``mark``, RSS at the end)."""
    samples: list[tuple[int, int]] = []
    done = threading.Event()
    with dask_client(workers=workers) as client:
        if warm_up:
            run_sweep(_subset(spec, spec.points[:2 * workers]), out=out / "warm", fmu_path=fmu_path, client=client,
                      progress=False)

        def sample():
            while not done.wait(0.25):
                try:
                    with open(out / "run" / "sweep.csv", "rb") as handle:
                        rows = handle.read().count(b"\n") - 1
                    samples.append((rows // 2, sum(client.run(_worker_rss).values()),
                                    client.run_on_scheduler(_worker_rss)))
                except (OSError, Exception):  # noqa: BLE001 (a sample missed is a sample missed)
                    pass

        thread = threading.Thread(target=sample, daemon=True)
        thread.start()
        try:
            result = run_sweep(spec, out=out / "run", fmu_path=fmu_path, client=client, progress=False)
        finally:
            done.set()
            thread.join()
        end_rss = sum(client.run(_worker_rss).values())
        end_scheduler = client.run_on_scheduler(_worker_rss)
    at_mark = [(rss, scheduler) for points, rss, scheduler in samples if points >= mark] or [(end_rss, end_scheduler)]
    return (result.seconds["points"], at_mark[0][0], end_rss, len(result.failed), at_mark[0][1], end_scheduler,
            len(samples))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="alternating rounds of the overhead run (default: 5)")
    parser.add_argument("--quick", action="store_true", help="a smoke run: 2 points for the overhead, one round, "
                        "8 for the thousand (figures not comparable)")
    parser.add_argument("--json", default=None, help="write the results to this JSON file (default, for a full run: "
                        "docs/bench/sweep.json, bench/_record.py)")
    args = parser.parse_args()
    fmu_path = default_fmu(Cache())
    full = load_sweep("sweep_thousand", fmu=fmu_path)
    if args.quick:
        args.repeats = 1
        small, thousand, mark = _subset(full, full.points[:2]), _subset(full, full.points[:8]), 4
    else:
        small, thousand, mark = _subset(full, full.points[:64]), full, 100
    print(f"sweep_thousand: {len(full.points)} points over {', '.join(full.axes)}; overhead on {len(small.points)}, "
          f"{args.repeats} rounds; {_load()} before")
    work = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    times = {"direct": [], 1: [], 2: []}
    inside, cpu, runner = [], [], []
    try:
        if not args.quick:
            _direct(_subset(full, full.points[64:66]), fmu_path, work / "warm-direct")  # imports, CasADi functions
        for repeat in range(args.repeats):
            seconds = _direct(small, fmu_path, work / f"direct-{repeat}")
            times["direct"].append(seconds)
            print(f"round {repeat + 1}: direct runner  {seconds:7.2f} s ({_load()})")
            for workers in (1, 2):
                with dask_client(workers=workers) as client:
                    if not args.quick:  # a smoke run times nothing: no warm-up
                        run_sweep(_subset(full, full.points[64:64 + 2 * workers]),
                                  out=work / f"warm-{workers}-{repeat}", fmu_path=fmu_path, client=client,
                                  progress=False)
                    result, in_tasks, cpu_s = _sweep_on(client, small, fmu_path, work / f"sweep-{workers}-{repeat}",
                                                        stream=workers == 1)
                seconds = result.seconds["points"]
                times[workers].append(seconds)
                extra = ""
                if workers == 1:
                    runner.append(result.seconds["runner"])
                    inside.append(in_tasks / seconds)
                    cpu.append(cpu_s / seconds)
                    extra = f"; runner's own work {result.seconds['runner']:.2f} s, inside tasks {in_tasks:.2f} s ({in_tasks / seconds:.1%} of the wall), worker CPU {cpu_s:.2f} s"
                print(f"round {repeat + 1}: sweep, {workers} worker{'s' if workers > 1 else ' '} {seconds:7.2f} s "
                      f"(then sweep.csv and plots {result.seconds['results']:.2f} s{extra}; this process's CPU "
                      f"{result.seconds['client_cpu']:.2f} s; {_load()})")
        overheads = [t1 / tr - 1 for t1, tr in zip(times[1], runner)]
        versus_direct = [t1 / td - 1 for t1, td in zip(times[1], times["direct"])]
        speedups = [t1 / t2 for t1, t2 in zip(times[1], times[2])]
        overhead, spread = statistics.median(overheads), max(overheads) - min(overheads)
        speedup = statistics.median(speedups)
        print(f"overhead per round: {', '.join(f'{o:.3f}' for o in overheads)} (against the direct runner: "
              f"{', '.join(f'{o:.3f}' for o in versus_direct)}, median {statistics.median(versus_direct):.3f}); "
              f"speedup_2v1 per round: "
              f"{', '.join(f'{s:.2f}' for s in speedups)}; 1 worker: inside tasks {statistics.median(inside):.1%} of "
              f"the wall, worker CPU/wall {statistics.median(cpu):.2f} (medians)")

        direct_s = _direct(thousand, fmu_path, work / "thousand-direct")
        print(f"{len(thousand.points)} points, direct runner: {direct_s:.1f} s, "
              f"{len(thousand.points) / direct_s:.2f} points/s ({_load()})")
        cluster_s, rss_mark, rss_end, failed, sched_mark, sched_end, n_samples = _thousand_on_cluster(
            thousand, fmu_path, work / "thousand", 2, mark, warm_up=not args.quick)
        points_per_s, direct_pps = len(thousand.points) / cluster_s, len(thousand.points) / direct_s
        rss_growth = rss_end / rss_mark - 1
        print(f"{len(thousand.points)} points, local cluster of 2 workers: {cluster_s:.1f} s, {points_per_s:.2f} "
              f"points/s ({points_per_s / direct_pps:.2f}x the direct runner's {direct_pps:.2f}); {failed} failed; "
              f"workers' RSS {rss_mark / 2**20:.0f} MiB at point {mark}, {rss_end / 2**20:.0f} MiB at the end "
              f"({_load()}); the scheduler's process (a LocalCluster's is this one) {sched_mark / 2**20:.0f} MiB at "
              f"point {mark}, {sched_end / 2**20:.0f} MiB at the end ({n_samples} samples)")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"{_load()} after")
    print(f"sweep: speedup_2v1={speedup:.3g} overhead={overhead:.3g} overhead_spread={spread:.3g} "
          f"points_per_s={points_per_s:.3g} rss_growth={rss_growth:.3g}")
    written = _record.write("sweep", {
        "points": len(small.points), "repeats": args.repeats,
        "direct_s": statistics.median(times["direct"]), "one_worker_s": statistics.median(times[1]),
        "two_workers_s": statistics.median(times[2]), "speedup_2v1": speedup, "overhead": overhead,
        "overhead_spread": spread, "overheads": overheads, "speedups": speedups,
        "overhead_vs_direct": statistics.median(versus_direct), "overheads_vs_direct": versus_direct,
        "thousand_points": len(thousand.points), "points_per_s": points_per_s,
        "direct_points_per_s": direct_pps, "rss_growth": rss_growth, "load_average": list(os.getloadavg())},
        path=args.json, quick=args.quick)
    if written:
        print(f"wrote {written}", file=sys.stderr)

if __name__ == "__main__":
    main()
