"""Tools the tests use outside Python. Through ``scripts/test.sh`` (which installs them and
sets ``PYCONTROL_REQUIRE_TOOLS=1``) a missing tool fails the test that needs it; run by
hand without them, such a test is skipped."""

import os

import pytest


def missing(message: str):
    """Fail (required) or skip (by hand) a test whose tool is missing."""
    if os.environ.get("PYCONTROL_REQUIRE_TOOLS") == "1" or os.environ.get("CI"):
        pytest.fail(f"{message} (scripts/test.sh installs it: scripts/install-tools.sh)")
    pytest.skip(message)
