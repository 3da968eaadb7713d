"""Cost of one Co-Simulation step of the exported controller FMUs, against the 1 ms hold.

``pycontrol export table1_case1 --controller NAME`` writes the controller FMU (FMI 3.0) of
the shipped Table 1 case 1 scenario (its networks trained once into the cache, or taken
from it), for NAME = ``gnn`` (the gated residual GNN, the default learned controller) and
``gnn_fc`` (the paper's GNN-FC). Each is stepped natively by the project's C importer
(``pycontrol/export/platform_driver.c``): the FMU's whole objective trajectory (10 s, 10 001
holds of 1 ms) ``--repeat`` times, ``fmi3DoStep`` timed alone (a monotonic clock around
each call). ``step_us`` is the mean wall time of one doStep; ``share_of_1ms`` that over the
hold period, the share of a 1 ms real-time step the controller takes. Beside it, the plant
FMU's doStep over the same holds (its embedded integrator), for scale.

Run: ``python bench/controller_fmu.py [--repeat 20] [--quick] [--json PATH]``. The last line
is ``controller_fmu: step_us=<t> share_of_1ms=<r>`` (the slower controller). ``--quick``:
the nominal inverse (no training), two repeats, for CI's smoke run.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import _record  # noqa: E402

from pycontrol.export import platform_driver as driver  # noqa: E402
from pycontrol.plant.fmu.build import host_platform  # noqa: E402

SCENARIO = "table1_case1"
HOLD = 1e-3  # [s]


def export(name: str, folder: Path, platform: str) -> Path:
    """``pycontrol export`` of ``name`` into ``folder``, binaries for ``platform`` alone (the
    one timed here); the FMI 3.0 controller FMU."""
    proc = subprocess.run([sys.executable, "-m", "pycontrol", "export", SCENARIO, "--controller", name,
                           "--platforms", platform, "--out", str(folder)], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)})
    if proc.returncode != 0:
        raise SystemExit(f"pycontrol export --controller {name} failed:\n{proc.stderr[-3000:]}")
    return folder / "Controller.fmu"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=20, help="runs of the whole trajectory per FMU")
    parser.add_argument("--quick", action="store_true", help="a smoke run: the nominal inverse, two repeats")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = parser.parse_args()
    names = ["nominal"] if args.quick else ["gnn", "gnn_fc"]
    repeat = 2 if args.quick else args.repeat  # 2: the reset between runs is exercised too
    host = host_platform().name
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name in names:
            fmu = driver.unpack(export(name, tmp / name, host), tmp / f"{name}-unpacked")
            import fmpy

            stop = float(fmpy.read_model_description(str(fmu.folder)).defaultExperiment.stopTime)
            t = np.arange(round(stop / HOLD) + 1) * HOLD
            step_us = driver.run(fmu, host, t=t, repeat=repeat, drivers=tmp / "drivers")
            rows[name] = {"step_us": step_us, "share_of_1ms": step_us * 1e-6 / HOLD, "holds": int(t.size),
                          "binary_bytes": fmu.library(host).stat().st_size}
            print(f"{name:8s} step_us={step_us:.3f} share_of_1ms={rows[name]['share_of_1ms']:.2e} "
                  f"({t.size} holds x {repeat})")
        plant = driver.unpack(tmp / names[0] / "ServoArm.fmu", tmp / "plant-unpacked")
        t = np.arange(round(10.0 / HOLD) + 1) * HOLD
        u = np.column_stack([0.46 + 0.02 * np.sin(t), 1.61 + 0.02 * np.cos(t)])
        plant_us = driver.run(plant, host, t=t, u=u, inputs=("u1", "u2"), repeat=repeat, drivers=tmp / "drivers")
        print(f"plant    step_us={plant_us:.3f} (ServoArm.fmu, its embedded integrator, for scale)")
    worst = max(rows, key=lambda n: rows[n]["step_us"])
    print(f"controller_fmu: step_us={rows[worst]['step_us']:.3g} share_of_1ms={rows[worst]['share_of_1ms']:.3g}")
    written = _record.write("controller_fmu", {
        "scenario": SCENARIO, "platform": host, "repeat": repeat, "controllers": rows, "slowest": worst,
        "step_us": rows[worst]["step_us"], "share_of_1ms": rows[worst]["share_of_1ms"], "plant_step_us": plant_us},
        path=args.json, quick=args.quick)
    if written:
        print(f"wrote {written}", file=sys.stderr)


if __name__ == "__main__":
    main()
