"""Render the benchmarks page, ``docs/benchmarks.md``, from what the benchmarks wrote
(``docs/bench/*.json``, see ``bench/_record.py``): per benchmark its summary figures, the
date, the commit and the machine's unit of plant work.

    python bench/_page.py            # write docs/benchmarks.md
    python bench/_page.py --check    # exit 1 if the page differs from its rendering
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "docs" / "bench"
PAGE = ROOT / "docs" / "benchmarks.md"

#: What each benchmark measures (its docstring's first line says more; ``python bench/NAME.py --help``).
ABOUT = {
    "experiments": "a shipped scenario from the command line, cold and warm, in units of plant work",
    "learning": "the mismatch set: gnn, identified, GNN-FC and ILC against the nominal inverse; identification "
                "and design times",
    "plant": "the plant FMU against SciPy's integrators, speed and accuracy",
    "sweep": "sweeps on Dask: speed-up with workers, the cost of a point beyond the runner's",
    "training": "the batch LM fit against the paper's backprop",
    "trajectory": "the minimum-time law against toppra and the paper's law",
    "zmax": "the appendix's Z_max ratio",
}


def _figures(record: dict) -> list[str]:
    skip = {"bench", "quick", "date", "commit", "unit_s", "scenarios", "rows", "paths"}
    out = []
    for key, value in sorted(record.items()):
        if key in skip or isinstance(value, (dict, list)):
            continue
        out.append(f"`{key}` = {value:.4g}" if isinstance(value, float) else f"`{key}` = {value}")
    return out


def render() -> str:
    lines = ["# Benchmarks", "",
             "Written by the benchmarks themselves: each full run of `python bench/NAME.py` writes",
             "`docs/bench/NAME.json` (its figures, the date, the commit and the machine's *unit of plant",
             "work*: a fresh process simulating the plant FMU for 10 s at 1 ms), and `python bench/_page.py`",
             "renders this page from those files. CI runs every benchmark in a quick mode, which checks",
             "that it runs and prints its line, not its speed.", ""]
    records = sorted(DATA.glob("*.json"))
    if not records:
        lines.append("No benchmark has written its figures yet.")
    for path in records:
        record = json.loads(path.read_text())
        name = record["bench"]
        lines += [f"## {name}", "", ABOUT.get(name, ""), "",
                  f"Run on {record['date']} at commit `{record['commit']}`, unit of plant work "
                  f"{record['unit_s']:.3g} s.", ""]
        lines += [f"* {item}" for item in _figures(record)]
        if isinstance(record.get("scenarios"), dict):
            lines += ["", "| scenario | " + " | ".join(next(iter(record["scenarios"].values()))["e_rms_cart_mm"])
                      + " | inside |", "|---" * (len(next(iter(record["scenarios"].values()))["e_rms_cart_mm"]) + 2)
                      + "|"]
            for scenario, row in record["scenarios"].items():
                values = " | ".join(f"{v:.3g}" for v in row["e_rms_cart_mm"].values())
                lines.append(f"| `{scenario}` | {values} | {100 * row['inside']:.0f} % |")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if docs/benchmarks.md is not the rendering")
    args = parser.parse_args()
    text = render()
    if args.check:
        if PAGE.read_text() != text:
            print("docs/benchmarks.md differs from its rendering: run python bench/_page.py", file=sys.stderr)
            sys.exit(1)
        return
    PAGE.write_text(text)
    print(f"wrote {PAGE}")


if __name__ == "__main__":
    main()
