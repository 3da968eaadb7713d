"""Shared fixtures: the FMUs are built fresh from the Modelica source once per session.

``fmu_path``/``fmu`` are the FMI 3.0 archive; ``fmu2_path``/``fmu2`` the FMI 2.0 one (same
source, same generated model core); ``any_fmu_path``/``any_fmu`` run a test on each
version in turn (ids ``fmi3``, ``fmi2``).
"""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # the tests' own oracles (arm_oracle)


@pytest.fixture(scope="session")
def fmu_path(tmp_path_factory) -> Path:
    from pycontrol.fmu.build import build_fmu

    return build_fmu(tmp_path_factory.mktemp("fmu") / "ServoArm.fmu")


@pytest.fixture(scope="session")
def fmu2_path(tmp_path_factory) -> Path:
    from pycontrol.fmu.build import build_fmu

    return build_fmu(tmp_path_factory.mktemp("fmu2") / "ServoArm-fmi2.fmu", fmi_version=2)


@pytest.fixture(scope="session")
def fmu(fmu_path):
    from pycontrol.plant import Fmu

    with Fmu(fmu_path) as f:
        yield f


@pytest.fixture(scope="session")
def fmu2(fmu2_path):
    from pycontrol.plant import Fmu

    with Fmu(fmu2_path) as f:
        yield f


@pytest.fixture(scope="session", params=[3, 2], ids=["fmi3", "fmi2"])
def fmi_version(request) -> int:
    return request.param


@pytest.fixture(scope="session")
def any_fmu_path(request, fmi_version) -> Path:
    return request.getfixturevalue("fmu_path" if fmi_version == 3 else "fmu2_path")


@pytest.fixture(scope="session")
def any_fmu(request, fmi_version):
    return request.getfixturevalue("fmu" if fmi_version == 3 else "fmu2")
