"""Tools the tests use outside Python. Through ``scripts/test.sh`` (which installs them and
sets ``PYCONTROL_REQUIRE_TOOLS=1``) a missing tool fails the test that needs it; run by
hand without them, such a test is skipped."""

import os
import re

import pytest


def missing(message: str):
    """Fail (required) or skip (by hand) a test whose tool is missing."""
    if os.environ.get("PYCONTROL_REQUIRE_TOOLS") == "1" or os.environ.get("CI"):
        pytest.fail(f"{message} (scripts/test.sh installs it: scripts/install-tools.sh)")
    pytest.skip(message)


#: Shipped scenarios whose trainings other tests train too (the same cache keys), by group:
#: ``mismatch`` with ``bench/learning.py --quick``, Table 1's case 3 and Fig. 9's viscous
#: variant with tests/test_table1.py and ``bench/table1.py --quick``, case 1 with
#: ``bench/zmax.py --quick``.
SHARED = {"mismatch": "mismatch.toml", "table1_case3": "table1 case 3", "fig9_viscous": "table1 case 3",
          "table1_case1": "table1 case 1"}


def shared_training(name: str) -> list:
    """Marks that keep the tests of scenario ``name`` on one xdist worker with the others that
    train the same networks (``--dist loadgroup``, scripts/test.sh): on two workers at once
    one would wait on the other's cache lock, its core idle. The mismatch scenarios of one
    plant share their region plan's trainings; :data:`SHARED` names the others."""
    match = re.fullmatch(r"mismatch_([abc])_\w+", name)
    if match:
        return [pytest.mark.xdist_group(f"plant {match.group(1)}")]
    return [pytest.mark.xdist_group(SHARED[name])] if name in SHARED else []


def shipped_run(folder, scenario) -> dict:
    """``pycontrol run SCENARIO --out FOLDER`` (the command's own code, in this process: a
    subprocess would add its ~2 s of imports per scenario), once per folder; the summary it
    wrote. The runner test checks these outputs and the mismatch set judges ``gnn`` on them."""
    import json

    from pycontrol.cli import main

    summary = folder / scenario.stem / "summary.json"
    if not summary.exists():
        assert main(["run", str(scenario), "--out", str(folder), "--quiet"]) == 0
    return json.loads(summary.read_text())
