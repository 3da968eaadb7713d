"""Table 1, Fig. 9 and the mismatched plant: the project's main job (``bash scripts/run.sh``
runs the same cases through ``pycontrol table1``), recorded for the README and the
benchmarks page: per Table 1 case our GNN-FC and GNN-NFC E_rms beside the paper's, per
Fig. 9 variant GNN-FC's, and on the mismatched plant the nominal inverse, GNN-FC and
``gnn``.

Run from the repository root::

    .venv/bin/python bench/table1.py [--quick] [--json PATH] [--jobs N]

(``--quick``: Table 1's case 3 alone, for CI.)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import _record  # noqa: E402

from pycontrol.cache import Cache  # noqa: E402
from pycontrol.experiment.table1 import PARTS, default_jobs, run_all  # noqa: E402


def _case(case) -> dict:
    """A case's figures: description, E_rms per controller [mm], the paper's where it has them."""
    summary = case.result.summary()
    record = {"description": summary["description"], "duration_s": summary["duration_s"],
              "e_rms_cart_mm": {n: c["e_rms_cart_mm"] for n, c in summary["controllers"].items() if "error" not in c}}
    if case.paper is not None:
        record.update(paper_e_fc_mm=case.paper["e_fc_mm"], paper_ratio=case.paper["ratio"], ratio=case.ratio,
                      v_max=case.v_max, plant={k: case.result.scenario.plant.parameters.get(k, 0.0) for k in ("D1", "mu1")})
    return record


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a smoke run: Table 1's case 3 alone")
    parser.add_argument("--json", default=None, help="write the figures here (default for a full run: docs/bench)")
    parser.add_argument("--jobs", type=int, default=default_jobs())
    args = parser.parse_args()
    parts, keys = (("table1",), ("case3",)) if args.quick else (PARTS, None)
    report = run_all(cache=Cache(), parts=parts, keys=keys, variants=False, jobs=args.jobs,
                     log=lambda line: print(line, file=sys.stderr, flush=True))
    table1 = {c.key: _case(c) for c in report.table1}
    fig9 = {c.key: _case(c) for c in report.fig9}
    mismatch = None if report.mismatch is None else _case(report.mismatch)
    e_fc = [c["e_rms_cart_mm"]["gnn_fc"] for c in table1.values()]
    ratios = [c["ratio"] for c in table1.values()]
    print(f"table1: e_fc_max_mm={max(e_fc):.3g} ratio_min={min(ratios):.3g}"
          + (f" mismatch_nominal_over_fc={report.mismatch_gain():.3g}" if mismatch else ""))
    written = _record.write("table1", {"table1": table1, "fig9": fig9, "mismatch": mismatch,
                                       "e_fc_max_mm": max(e_fc), "ratio_min": min(ratios)},
                            path=args.json, quick=args.quick)
    if written:
        print(f"wrote {written}", file=sys.stderr)


if __name__ == "__main__":
    main()
