"""A shipped scenario from the command line, cold and warm, in units of plant work.

One unit of plant work: a fresh Python process that simulates the plant FMU for 10 s at
1 ms commands through ``fmpy.simulate_fmu``'s own Co-Simulation loop. Measured side by
side, in turn, ``--repeats`` times each (medians; these machines are noisy):

* ``unit``: that process;
* ``cold``: ``pycontrol run table1_case1`` in a fresh process with no trained network and
  no teaching patterns in its cache (the plant FMU and the compiled kernels, built once
  per machine from their sources, are there: ``first`` times a run with nothing at all);
* ``warm``: the same run again, everything cached (a rerun reads its networks).

Last line: ``experiments: cold_units=<c> warm_units=<w>`` (goals: <= 30 and <= 15).

    python bench/experiments.py [--scenario table1_case1] [--repeats 3] [--quick] [--json PATH]

(``--quick``: ``fig7_corner``, one repeat, the FMU, the kernels, the derived dynamics and the
time laws taken from the environment's cache, for CI: a smoke run, its units are not the goal's.)
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import _record  # noqa: E402

UNIT = _record.UNIT


def timed(cmd, env) -> float:
    began = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - began
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, cmd))} failed:\n{proc.stderr[-3000:]}")
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="table1_case1")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true",
                        help="a smoke run: fig7_corner (no training), one repeat, the plant FMU, kernels, derived "
                             "dynamics and time laws copied from the environment's cache, no first-ever run")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = parser.parse_args()
    if args.quick:
        args.scenario, args.repeats = "fig7_corner", 1
    python = sys.executable
    from pycontrol.cache import Cache
    from pycontrol.plant import default_fmu

    with tempfile.TemporaryDirectory(prefix="pycontrol-bench-") as tmp:
        tmp = Path(tmp)
        cache = tmp / "cache"
        if args.quick:  # what is built once per machine, from the environment's cache (built there if missing)
            default_fmu(Cache())
            for kind in ("fmus", "kernels", "dynamics", "time_laws"):
                if (Cache().root / kind).is_dir():
                    shutil.copytree(Cache().root / kind, cache / kind)
        env = {**os.environ, "PYCONTROL_CACHE": str(cache), "MPLBACKEND": "agg"}
        run = [python, "-m", "pycontrol", "run", args.scenario, "--out", str(tmp / "out")]
        # nothing cached: builds the FMU, compiles the kernels, trains (not run in a quick run)
        first = None if args.quick else timed(run, env)

        fmu = default_fmu(Cache(cache))
        unit, cold, warm = [], [], []
        for _ in range(args.repeats):
            unit.append(timed([python, "-c", UNIT, str(fmu)], env))
            for kind in ("networks", "patterns"):
                shutil.rmtree(cache / kind, ignore_errors=True)
            cold.append(timed(run, env))
            warm.append(timed(run, env))
        u, c, w = (statistics.median(x) for x in (unit, cold, warm))
        load = os.getloadavg()[0]
        print(f"{args.scenario}, median of {args.repeats}, load average {load:.1f} on {os.cpu_count()} cores")
        print(f"  unit of plant work (fmpy.simulate_fmu, 10 s at 1 ms, fresh process): {u:.2f} s "
              f"(min {min(unit):.2f}, max {max(unit):.2f})")
        print(f"  cold (no networks cached):  {c:6.2f} s  = {c / u:5.1f} units (min {min(cold):.2f}, max {max(cold):.2f})")
        print(f"  warm (networks cached):     {w:6.2f} s  = {w / u:5.1f} units (min {min(warm):.2f}, max {max(warm):.2f})")
        if first is not None:
            print(f"  first ever (empty cache: FMU build, kernel compilation, training): {first:.1f} s")
        print(f"experiments: cold_units={c / u:.1f} warm_units={w / u:.1f}")
    written = _record.write("experiments", {
            "scenario": args.scenario, "repeats": args.repeats,
            "unit_s": u, "cold_s": c, "warm_s": w, "first_s": first, "cold_units": c / u, "warm_units": w / u,
            "load_average": load}, path=args.json, quick=args.quick, unit_s=u)
    if written:
        print(f"wrote {written}", file=sys.stderr)


if __name__ == "__main__":
    main()
