"""What every benchmark writes: its figures as JSON, stamped with the date, the commit and
the machine's unit of plant work, so the benchmarks page (``bench/_page.py`` renders
``docs/benchmarks.md`` from ``docs/bench/*.json``) says when, on what and how fast the
machine was. A full run writes ``docs/bench/<bench>.json`` unless ``--json`` says where;
a ``--quick`` run (CI's smoke run: its figures are not the goals') writes only to ``--json``.

The unit of plant work: a fresh Python process that simulates the plant FMU for 10 s at
1 ms through ``fmpy.simulate_fmu`` (as ``bench/experiments.py`` times it), the median of
three; it lets figures from machines of different speed be compared.
"""

from __future__ import annotations

import datetime
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAGE_DATA = ROOT / "docs" / "bench"

UNIT = """
import sys, numpy as np, fmpy
t = np.arange(0.0, 10.0 + 5e-4, 1e-3)
u = np.zeros(t.size, dtype=[("time", float), ("u1", float), ("u2", float)])
u["time"], u["u1"], u["u2"] = t, 0.5 + 0.05 * np.sin(t), 1.4 + 0.05 * np.cos(t)
fmpy.simulate_fmu(sys.argv[1], fmi_type="CoSimulation", stop_time=10.0, step_size=1e-3, output_interval=1e-3,
                  input=u)
"""


def unit_seconds(fmu, *, repeats: int = 3, env=None) -> float:
    """The median wall time [s] of one unit of plant work on this machine."""
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", UNIT, str(fmu)], env=env, capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(f"the unit of plant work failed:\n{proc.stderr[-3000:]}")
        times.append(time.perf_counter() - began)
    return statistics.median(times)


def commit(checkout: Path = ROOT) -> str:
    """The commit of ``checkout`` (this one by default; ``unknown`` outside git), ``+`` when
    it has changes."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=checkout, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=checkout,
                               capture_output=True, text=True).stdout.strip()
        return head + ("+" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def write(bench: str, data: dict, *, path: str | None, quick: bool, unit_s: float | None = None,
          measured: Path = ROOT) -> Path | None:
    """Write ``data`` with ``bench``, ``quick``, ``date``, ``commit`` (of the checkout the
    run ``measured``: this one unless given) and ``unit_s`` (measured here unless given) to
    ``path``, or for a full run without one to ``docs/bench/<bench>.json``."""
    if path is None and quick:
        return None
    target = Path(path) if path is not None else PAGE_DATA / f"{bench}.json"
    if unit_s is None:
        from pycontrol.plant import default_fmu

        unit_s = unit_seconds(default_fmu(), repeats=1 if quick else 3)
    record = {"bench": bench, "quick": quick, "date": datetime.date.today().isoformat(), "commit": commit(measured),
              "unit_s": unit_s, **data}
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    return target
