"""The Z_max trade-off of the appendix initialization, measured: for Z_max = ratio x the
training trajectory's range, the untrained and the trained GNN-FC's Cartesian E_rms on
the Table 1 circle, and how far out the network's output falls to zero.

Run from the repository root::

    .venv/bin/python bench/zmax.py [--ratios 3,5,10,20,30,100] [--cases case1,case2] [--quick] [--json PATH]

(``--quick``: the scenario's own ratio, 20, on case 1 only, for CI: its trained network is
the one ``pycontrol run table1_case1`` trains, so the suite trains it once.)

The Table 1 scenario files run through :func:`pycontrol.experiment.runner.run_scenario` with only
``training.z_max_ratio`` changed; the "limiting" column is where, in multiples of the
operating range, a sub-network's output has fallen below 1 % of ``a Z_max`` (about
3 Z_max; the appendix wants it near the range).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import _record  # noqa: E402

from pycontrol.experiment import scenario  # noqa: E402
from pycontrol.experiment.runner import run_scenario  # noqa: E402
from pycontrol.experiment.table1 import TABLE1  # noqa: E402
from pycontrol.learning.network import subnetwork  # noqa: E402
from pycontrol.plant import Fmu  # noqa: E402
from pycontrol.resources import scenario_dir  # noqa: E402

SCENARIO_DIR = scenario_dir()


def limiting_multiple(ratio: float) -> float:
    """Smallest |z| / range beyond which |phi(z)| < 1 % of a Z_max (a = 1, range = 1)."""
    z = np.linspace(0, 10 * ratio, 200001)
    above = np.flatnonzero(np.abs(subnetwork(z, a=1.0, z_max=ratio)) >= 0.01 * ratio)
    return float(z[above[-1]])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ratios", default="3,5,10,20,30,100")
    parser.add_argument("--cases", default="case1,case2")
    parser.add_argument("--quick", action="store_true", help="a smoke run: ratio 20 on case 1 only")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = parser.parse_args()
    if args.quick:
        args.ratios, args.cases = "20", "case1"
    ratios = [float(r) for r in args.ratios.split(",")]
    keys = args.cases.split(",")
    rows = {}
    with Fmu() as fmu:
        for key in keys:
            case = scenario.load(SCENARIO_DIR / f"{TABLE1[key]}.toml")
            for ratio in ratios:
                training = case.training.model_copy(update={"z_max_ratio": ratio})
                controllers = case.controllers.model_copy(update={"compare": ["gnn_untrained", "gnn_fc"]})
                sc = case.model_copy(update={"training": training, "controllers": controllers})
                result = run_scenario(sc, base_dir=SCENARIO_DIR, fmu=fmu)
                scores = [result.controllers[n].metrics.e_rms_cart_mm for n in ("gnn_untrained", "gnn_fc")]
                rows[(key, ratio)] = scores
                print(f"{key} ratio {ratio:6g}: untrained {scores[0]:.3e} mm, "
                      f"trained {scores[1]:.3e} mm", flush=True)
    print()
    print(f"{'ratio':>6s} {'limiting [x range]':>19s} " + " ".join(
        f"{k + ' untrained':>16s} {k + ' trained':>14s}" for k in keys))
    for ratio in ratios:
        print(f"{ratio:6g} {limiting_multiple(ratio):19.1f} " + " ".join(
            f"{rows[(k, ratio)][0]:16.3e} {rows[(k, ratio)][1]:14.3e}" for k in keys))
    best = min(ratios, key=lambda r: max(rows[(k, r)][1] for k in keys))
    print(f"zmax: best_ratio={best:g} " + " ".join(f"{k}_trained_mm={rows[(k, best)][1]:.3e}" for k in keys))
    written = _record.write("zmax", {
            "best_ratio": best,
            "rows": [{"case": k, "ratio": r, "limiting_multiple": limiting_multiple(r), "untrained_mm": rows[(k, r)][0],
                      "trained_mm": rows[(k, r)][1]} for k in keys for r in ratios]}, path=args.json, quick=args.quick)
    if written:
        print(f"wrote {written}", file=sys.stderr)


if __name__ == "__main__":
    main()
