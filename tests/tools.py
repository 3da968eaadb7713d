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


def shared_training(name: str) -> list:
    """Marks that keep the tests of scenario ``name`` on one xdist worker with the others that
    train the same networks (``--dist loadgroup``, scripts/test.sh): the mismatch scenarios
    of one plant share their region plan's trainings, and on two workers at once one would
    wait on the other's cache lock, its core idle."""
    match = re.fullmatch(r"mismatch_([abc])_\w+", name)
    return [pytest.mark.xdist_group(f"plant {match.group(1)}")] if match else []
