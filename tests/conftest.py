"""Shared fixtures.

* The FMUs are built fresh from the Modelica source once per session: ``fmu_path``/``fmu``
  the FMI 3.0 archive, ``fmu2_path``/``fmu2`` the FMI 2.0 one (same source, same generated
  model core); ``any_fmu_path``/``any_fmu`` run a test on each version in turn (ids
  ``fmi3``, ``fmi2``).
* The whole run (all xdist workers, the CLI subprocesses) shares one fresh cache folder
  (``PYCONTROL_CACHE``, the ``cache`` fixture), so a network trained by one test is reused
  by the others and nothing is read from, or left in, the user's own cache.
"""

import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # the tests' own oracles (arm_oracle)


def pytest_configure(config):
    if not hasattr(config, "workerinput"):  # the controlling process: before workers start
        config._pycontrol_cache = tempfile.mkdtemp(prefix="pycontrol-test-cache-")
        os.environ["PYCONTROL_CACHE"] = config._pycontrol_cache


def pytest_unconfigure(config):
    folder = getattr(config, "_pycontrol_cache", None)
    if folder:
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="session")
def cache():
    """The run's shared :class:`pycontrol.cache.Cache`."""
    from pycontrol.cache import Cache

    return Cache(os.environ["PYCONTROL_CACHE"])


@pytest.fixture(scope="session")
def shipped_runs(tmp_path_factory) -> Path:
    """The folder the shipped scenarios' runs go to, shared by the tests of a worker
    (``tools.shipped_run``)."""
    return tmp_path_factory.mktemp("shipped-runs")


@pytest.fixture(scope="session")
def fmu_path(tmp_path_factory) -> Path:
    from pycontrol.plant.fmu.build import build_fmu

    return build_fmu(tmp_path_factory.mktemp("fmu") / "ServoArm.fmu")


@pytest.fixture(scope="session")
def fmu2_path(tmp_path_factory) -> Path:
    from pycontrol.plant.fmu.build import build_fmu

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


@pytest.fixture(scope="session")
def small_controller(tmp_path_factory):
    """A controller FMU of each FMI version small enough for the fuzz test and the call-level
    checks: the nominal inverse (small friction) along a 2 cm circle in 1 s, averaged over
    1 ms holds. Returns ``(controller, quadrature, {3: path, 2: path})``."""
    from pycontrol.control.controllers import NominalInverse
    from pycontrol.export.controller_fmu import build_controller_fmu
    from pycontrol.model.dynamics import NominalModel
    from pycontrol.motion.paths import Circle
    from pycontrol.motion.trajectory import fixed_period

    controller = NominalInverse(NominalModel({"D1": 0.008, "D2": 0.008, "mu1": 0.0008, "mu2": 0.0008},
                                             sign_smoothing=1e-3))
    quadrature = controller.hold_quadrature(fixed_period(Circle((0.28, 0.12), 0.02), period=1.0), dt=1e-3)
    folder = tmp_path_factory.mktemp("controller")
    paths = {v: build_controller_fmu(folder / f"Controller-fmi{v}.fmu", controller, quadrature, fmi_version=v,
                                     about="a 1 s circle") for v in (3, 2)}
    return controller, quadrature, paths
