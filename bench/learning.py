"""Learning off the training curve: the shipped mismatch set, per scenario.

For every shipped mismatch scenario (``scenarios/mismatch*.toml``: plants the nominal
model gets wrong, on contours inside and outside the trained region) prints the Cartesian
E_rms [mm] of the nominal inverse, the paper's GNN-FC, the gated residual network ``gnn``
(the default learned controller) and ILC after k trials on the test motion itself, with
``gnn``'s coverage of the test motion, its gain over the nominal inverse and whether it
keeps within ``1.05 x nominal + 1e-4 mm``. Last line::

    learning: worst_vs_nominal=<r> median_gain_in_coverage=<g>

``worst_vs_nominal``: the largest ``gnn / nominal`` over the set (<= 1.05 is the goal);
``median_gain_in_coverage``: the median ``nominal / gnn`` over the scenarios whose test
motion is at least :data:`IN_COVERAGE` inside gnn's training envelope (>= 10 the goal).

    python bench/learning.py [--no-paper] [--trials 5] [--cache DIR] [--quick] [--json PATH]

(``--quick``: ``mismatch.toml`` alone, no GNN-FC, one ILC trial, no re-teaching, for CI.)

Then re-teaching on the job: ``--reteach`` (default ``mismatch_c_pentagon``) with the test
motion added to its training plan (``training.motions``, ``test_motion = true``), after 1,
2 and 3 collect/refit rounds, beside ILC after as many trials: what each gets from
repeating the task itself.

Networks are cached (``$PYCONTROL_CACHE`` or ``--cache``): a second run only drives the
plant. ``--no-paper`` skips GNN-FC (its fit is the slow part).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

#: A test motion counts as inside gnn's coverage when at least this fraction is inside.
IN_COVERAGE = 0.9
#: gnn's bound against the nominal inverse (issue: never worse than the model).
BOUND_FACTOR, BOUND_MM = 1.05, 1e-4


def main() -> None:
    from pycontrol.cache import Cache
    from pycontrol.experiment.runner import run_scenario
    from pycontrol.experiment.scenario import load
    from pycontrol.plant import Fmu
    from pycontrol.resources import shipped_scenarios

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--no-paper", action="store_true", help="skip GNN-FC")
    parser.add_argument("--trials", type=int, default=5, help="ILC trials (default %(default)s)")
    parser.add_argument("--cache", default=None, help="cache folder")
    parser.add_argument("--reteach", default="mismatch_c_pentagon", help="scenario re-taught on its own motion")
    parser.add_argument("--quick", action="store_true", help="a smoke run: mismatch.toml only (the paper's single "
                        "training curve), no GNN-FC, 1 ILC trial, no re-teaching")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = parser.parse_args()
    if args.quick:
        args.no_paper, args.trials, args.reteach = True, 1, ""
    compare = ["nominal", *([] if args.no_paper else ["gnn_fc"]), "gnn", "ilc"]
    names = [n for n in shipped_scenarios() if n.startswith("mismatch")]
    if args.quick:
        names = ["mismatch"]
    rows = {}
    print(f"{'scenario':22s}{'nominal':>10s}{'GNN-FC':>10s}{'gnn':>10s}{'ILC k=' + str(args.trials):>10s}"
          f"{'gain':>10s}{'inside':>8s}{'bound':>7s}{'s':>6s}   (Cartesian E_rms [mm])")
    ratios, gains = [], []
    with Fmu() as fmu:
        for name in names:
            scenario = load(name, fmu=fmu)
            controllers = scenario.controllers.model_copy(update={"compare": compare, "ilc_trials": args.trials})
            scenario = scenario.model_copy(update={"controllers": controllers})
            began = time.perf_counter()
            result = run_scenario(scenario, base_dir=shipped_scenarios()[name].parent, fmu=fmu,
                                  cache=Cache(args.cache))
            e = {n: result.e_rms_cart_mm(n) for n in compare}
            coverage = result.controllers["gnn"].coverage.inside
            ratios.append(e["gnn"] / e["nominal"])
            ok = e["gnn"] <= BOUND_FACTOR * e["nominal"] + BOUND_MM
            if coverage >= IN_COVERAGE:
                gains.append(e["nominal"] / e["gnn"])
            fc = "" if args.no_paper else f"{e['gnn_fc']:10.3g}"
            rows[name] = {"e_rms_cart_mm": e, "inside": coverage, "bound_ok": ok}
            print(f"{name:22s}{e['nominal']:10.3g}{fc:>10s}{e['gnn']:10.3g}{e['ilc']:10.3g}"
                  f"{e['nominal'] / e['gnn']:10.3g}{100 * coverage:7.0f}%{'ok' if ok else 'NO':>7s}"
                  f"{time.perf_counter() - began:6.0f}")
    print(f"(gain: nominal / gnn; inside: gnn's coverage of the test motion; bound: gnn <= {BOUND_FACTOR:g} x "
          f"nominal + {BOUND_MM:g} mm; in coverage: inside >= {100 * IN_COVERAGE:.0f} %)")
    if args.reteach:
        reteach(args.reteach, Cache(args.cache))
    median = statistics.median(gains) if gains else float("nan")
    print(f"learning: worst_vs_nominal={max(ratios):.3g} median_gain_in_coverage={median:.3g}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({
            "bench": "learning", "quick": args.quick, "scenarios": rows, "worst_vs_nominal": max(ratios),
            "median_gain_in_coverage": None if not gains else median}, indent=1))


def reteach(name: str, cache) -> None:
    """gnn with the test motion among its training motions, round by round, and ILC."""
    from pycontrol.experiment.runner import run_scenario
    from pycontrol.experiment.scenario import TrainingMotion, load
    from pycontrol.plant import Fmu
    from pycontrol.resources import shipped_scenarios

    print(f"\nre-teaching on the job, {name}: the test motion added to the training plan "
          "(Cartesian E_rms [mm])")
    print(f"  {'rounds / trials':16s}{'gnn':>10s}{'inside':>8s}{'ILC':>10s}")
    with Fmu() as fmu:
        base = load(name, fmu=fmu)
        for k in (1, 2, 3):
            training = base.training.model_copy(update={
                "motions": [*base.training.motions, TrainingMotion(test_motion=True)], "rounds": k})
            controllers = base.controllers.model_copy(update={"compare": ["nominal", "gnn", "ilc"], "ilc_trials": k})
            scenario = base.model_copy(update={"training": training, "controllers": controllers})
            result = run_scenario(scenario, base_dir=shipped_scenarios()[name].parent, fmu=fmu, cache=cache)
            print(f"  {k:<16d}{result.e_rms_cart_mm('gnn'):10.3g}"
                  f"{100 * result.controllers['gnn'].coverage.inside:7.0f}%{result.e_rms_cart_mm('ilc'):10.3g}")
        print(f"  (nominal inverse: {result.e_rms_cart_mm('nominal'):.3g} mm)")


if __name__ == "__main__":
    main()
