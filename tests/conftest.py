"""Shared fixtures: the FMU is built fresh from the Modelica source once per session."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # the tests' own oracles (arm_oracle)


@pytest.fixture(scope="session")
def fmu_path(tmp_path_factory) -> Path:
    from pycontrol.fmu.build import build_fmu

    return build_fmu(tmp_path_factory.mktemp("fmu") / "ServoArm.fmu")


@pytest.fixture(scope="session")
def fmu(fmu_path):
    from pycontrol.plant import Fmu

    with Fmu(fmu_path) as f:
        yield f
