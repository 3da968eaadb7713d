"""The plant drive's cost per 1 ms hold against the FMU's own step, measured side by side.

One drive: ``pycontrol.plant.simulate`` of the plant FMU (an open handle, extracted once,
as the runner holds it) over a 10 s motion at 1 ms (10 001 held commands): instantiation,
initialization and the loop over the holds, Co-Simulation (one ``fmi3DoStep`` per hold).
Timed for both loop engines, alternating, ``--repeats`` times each (medians):

* ``c``: the compiled loop (``pycontrol/plant/drive_loop.c``), the default;
* ``fmpy``: the Python loop through fmpy's calls, the reference.

Beside them, in the same run, the FMU's own work: the project's C importer
(``pycontrol/export/platform_driver.c``) steps the same FMU binary over the same holds,
each ``fmi3DoStep`` timed alone (``fmu_step_us``). ``vs_fmu_step`` is the compiled drive's
cost per hold over that: what the drive adds to the FMU's own compute. The Model Exchange
drive (CVODE restarted at every hold) is timed the same way for both engines, over the
first second. Both engines' results are compared: they must agree to the bit.

Last line: ``drive: us_per_hold=<t> vs_fmu_step=<r>`` (goal: ``vs_fmu_step`` at most 3).

    python bench/drive.py [--repeats 5] [--quick] [--json PATH]

(``--quick``: 1 s of motion, one repeat, for CI: a smoke run, its figures mean nothing.)
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import _record  # noqa: E402

from pycontrol.export import platform_driver as importer  # noqa: E402
from pycontrol.plant import Fmu, default_fmu, simulate  # noqa: E402
from pycontrol.plant.fmu.build import host_platform  # noqa: E402

HOLD = 1e-3  # [s]
ENGINES = ("c", "fmpy")


def commands(seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """Hold instants (N,) [s] and smooth joint commands (N, 2) [rad] over ``seconds``."""
    t = np.arange(round(seconds / HOLD) + 1) * HOLD
    return t, np.column_stack([0.46 + 0.02 * np.sin(t), 1.61 + 0.02 * np.cos(t)])


def timed_drives(fmu: Fmu, t, u, interface: str, repeats: int) -> tuple[dict, bool]:
    """Median seconds of one drive per engine (alternating), and whether they agree to the bit."""
    seconds = {engine: [] for engine in ENGINES}
    results = {}
    for _ in range(repeats):
        for engine in ENGINES:
            began = time.perf_counter()
            results[engine] = simulate(u, t=t, interface=interface, fmu=fmu, engine=engine)
            seconds[engine].append(time.perf_counter() - began)
    same = all(np.array_equal(getattr(results["c"], k), getattr(results["fmpy"], k)) for k in ("q", "qd", "tau"))
    return {engine: statistics.median(s) for engine, s in seconds.items()}, same


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="a smoke run: 1 s of motion, one repeat")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = parser.parse_args()
    repeats, seconds = (1, 1.0) if args.quick else (args.repeats, 10.0)
    t, u = commands(seconds)
    holds = t.size - 1
    path = default_fmu()
    host = host_platform().name
    with tempfile.TemporaryDirectory(prefix="pycontrol-bench-drive-") as tmp, Fmu(path) as fmu:
        simulate(u[:10], t=t[:10], interface="CoSimulation", fmu=fmu)  # the loop's library compiled or loaded
        cs, cs_same = timed_drives(fmu, t, u, "CoSimulation", repeats)
        unpacked = importer.unpack(path, Path(tmp) / "plant")
        fmu_step_us = importer.run(unpacked, host, t=t, u=u, inputs=("u1", "u2"), repeat=max(repeats, 2),
                                   drivers=Path(tmp) / "drivers")
        me_t, me_u = t[: round(1.0 / HOLD) + 1], u[: round(1.0 / HOLD) + 1]
        me, me_same = timed_drives(fmu, me_t, me_u, "ModelExchange", repeats)
    us = {engine: s / holds * 1e6 for engine, s in cs.items()}
    me_us = {engine: s / (me_t.size - 1) * 1e6 for engine, s in me.items()}
    ratio = us["c"] / fmu_step_us
    print(f"{holds} holds of {HOLD * 1e3:g} ms, median of {repeats}, FMU {path.name}")
    print(f"  FMU's own step (C importer, doStep alone): {fmu_step_us:.2f} us")
    for engine in ENGINES:
        print(f"  Co-Simulation drive, {engine:4s}: {us[engine]:7.2f} us per hold = {us[engine] / fmu_step_us:5.1f} "
              f"FMU steps")
    print(f"  compiled loop {us['fmpy'] / us['c']:.1f}x faster than fmpy's; same results to the bit: {cs_same}")
    print(f"  Model Exchange (CVODE per hold, {me_t.size - 1} holds): c {me_us['c']:.1f} us, fmpy {me_us['fmpy']:.1f} "
          f"us per hold ({me_us['fmpy'] / me_us['c']:.1f}x); same results to the bit: {me_same}")
    print(f"drive: us_per_hold={us['c']:.3g} vs_fmu_step={ratio:.3g}")
    written = _record.write("drive", {
        "holds": holds, "repeats": repeats, "fmu_step_us": fmu_step_us, "us_per_hold": us["c"],
        "fmpy_us_per_hold": us["fmpy"], "vs_fmu_step": ratio, "speedup_vs_fmpy": us["fmpy"] / us["c"],
        "me_us_per_hold": me_us["c"], "me_fmpy_us_per_hold": me_us["fmpy"], "same_bits": bool(cs_same and me_same)},
        path=args.json, quick=args.quick)
    if written:
        print(f"wrote {written}", file=sys.stderr)
    if not (cs_same and me_same):
        raise SystemExit("the compiled and the fmpy loops disagree")


if __name__ == "__main__":
    main()
