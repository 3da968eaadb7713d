"""The Z_max trade-off of the appendix initialization, measured: for Z_max = ratio x the
training trajectory's range, the untrained and the trained GNN-FC's Cartesian E_rms on
the Table 1 circle, and how far out the network's output falls to zero.

Run from the repository root::

    /work/venv/bin/python bench/zmax.py [--ratios 3,5,10,20,30,100] [--cases case1,case2]

Same pipeline as ``pycontrol table1`` (one collect/refit round, staged LM fit); the
"limiting" column is where, in multiples of the operating range, a sub-network's output
has fallen below 1 % of ``a Z_max`` (about 3 Z_max; the appendix wants it near the range).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pycontrol import controllers as ctl  # noqa: E402
from pycontrol.gnn import subnetwork  # noqa: E402
from pycontrol.metrics import run_metrics  # noqa: E402
from pycontrol.plant import Fmu  # noqa: E402
from pycontrol.table1 import TABLE1_CASES, Setup, _initial, nominal_model, trajectories  # noqa: E402
from pycontrol.training import learn  # noqa: E402


def limiting_multiple(ratio: float) -> float:
    """Smallest |z| / range beyond which |phi(z)| < 1 % of a Z_max (a = 1, range = 1)."""
    z = np.linspace(0, 10 * ratio, 200001)
    above = np.flatnonzero(np.abs(subnetwork(z, a=1.0, z_max=ratio)) >= 0.01 * ratio)
    return float(z[above[-1]])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ratios", default="3,5,10,20,30,100")
    parser.add_argument("--cases", default="case1,case2")
    args = parser.parse_args()
    ratios = [float(r) for r in args.ratios.split(",")]
    cases = [c for c in TABLE1_CASES if c.key in args.cases.split(",")]
    rows = {}
    with Fmu() as fmu:
        for case in cases:
            nominal = nominal_model(case, fmu)
            for ratio in ratios:
                setup = replace(Setup(), z_max_ratio=ratio)
                train, test = trajectories(case, setup)
                tau_max = ctl.torque_limits(fmu, case.plant_parameters)
                start = _initial(nominal, train, setup, friction=True, case=case)
                trained = learn(start, train, params=case.plant_parameters, fmu=fmu).network
                scores = []
                for net in (start, trained):
                    run = ctl.drive(ctl.GnnController(net), test, params=case.plant_parameters, fmu=fmu)
                    scores.append(run_metrics(run, tau_max=tau_max).e_rms_cart_mm)
                rows[(case.key, ratio)] = scores
                print(f"{case.key} ratio {ratio:6g}: untrained {scores[0]:.3e} mm, "
                      f"trained {scores[1]:.3e} mm", flush=True)
    print()
    print(f"{'ratio':>6s} {'limiting [x range]':>19s} " + " ".join(
        f"{c.key + ' untrained':>16s} {c.key + ' trained':>14s}" for c in cases))
    for ratio in ratios:
        print(f"{ratio:6g} {limiting_multiple(ratio):19.1f} " + " ".join(
            f"{rows[(c.key, ratio)][0]:16.3e} {rows[(c.key, ratio)][1]:14.3e}" for c in cases))
    best = min(ratios, key=lambda r: max(rows[(c.key, r)][1] for c in cases))
    print(f"zmax: best_ratio={best:g} " + " ".join(
        f"{c.key}_trained_mm={rows[(c.key, best)][1]:.3e}" for c in cases))


if __name__ == "__main__":
    main()
