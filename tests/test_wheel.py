"""A wheel of the project works anywhere (issue 8): built, installed (not editable) into a
fresh virtual environment whose dependencies meet the wheel's pinned requirements (`pip
check`), and used from an empty folder: the Modelica source and the shipped scenarios come
with the package."""

import json
import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(python, pycontrol executable, environment) of a fresh venv holding the wheel."""
    base = tmp_path_factory.mktemp("wheel")
    dist = base / "dist"
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(dist), str(ROOT)],
                           capture_output=True, text=True, timeout=600)
    assert built.returncode == 0, f"pip wheel failed:\n{built.stdout[-3000:]}\n{built.stderr[-5000:]}"
    wheel = next(dist.glob("pycontrol-*.whl"))
    env_dir = base / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)  # the suite's pip installs into it (pip --python)
    python = env_dir / "bin" / "python"
    pip = [sys.executable, "-m", "pip", "--python", str(python)]
    # The dependencies come from the suite's own environment (a path line in a .pth file: its
    # folder goes on sys.path after the venv's own, and the editable install's finder there
    # is not loaded), the wheel itself is installed alone; `pip check` then holds its pinned
    # requirements against what is installed. Installing them anew from the registry took
    # 43 s of the suite (measured) and tested pip more than the wheel.
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                          capture_output=True, text=True, check=True).stdout.strip()
    ours = subprocess.run([sys.executable, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                          capture_output=True, text=True, check=True).stdout.strip()
    Path(site, "suite_dependencies.pth").write_text(ours + "\n")
    proc = subprocess.run([*pip, "install", "--quiet", "--no-deps", "--no-compile", str(wheel)],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    proc = subprocess.run([*pip, "check"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:]
    where = subprocess.run([str(python), "-c", "import pycontrol; print(pycontrol.__file__)"], cwd=base,
                           capture_output=True, text=True, check=True).stdout.strip()
    assert Path(where).is_relative_to(site), f"pycontrol imported from {where}, not the wheel"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PYCONTROL_CACHE"] = str(base / "cache")  # a cold cache: the FMU is built from the wheel's data
    env["MPLBACKEND"] = "svg"
    return python, env_dir / "bin" / "pycontrol", env, wheel


def test_the_wheel_carries_the_modelica_source_and_the_scenarios(installed):
    import zipfile

    names = zipfile.ZipFile(installed[3]).namelist()
    assert "pycontrol/data/modelica/ContourArm/ServoArm.mo" in names
    assert "pycontrol/data/modelica/ContourArm/Components/package.order" in names
    assert "pycontrol/data/scenarios/table1_case1.toml" in names
    assert "pycontrol/data/scenarios/data/pentagon.csv" in names
    assert "pycontrol/plant/fmu/fmi3_wrapper.c" in names
    assert "pycontrol/plant/fmu/fmu_common.c" in names and "pycontrol/export/controller_core.c" in names


def test_commands_work_from_an_empty_folder(installed, tmp_path):
    python, pycontrol, env, _ = installed
    work = tmp_path / "empty"
    work.mkdir()

    def run(*args, tool=pycontrol):
        proc = subprocess.run([str(tool), *map(str, args)], cwd=work, env=env, capture_output=True, text=True,
                              timeout=900)
        assert proc.returncode == 0, (args, proc.stdout[-2000:], proc.stderr[-3000:])
        assert "Traceback" not in proc.stderr
        return proc.stdout

    assert "built" in run("build-fmu", "--out", "x.fmu") and (work / "x.fmu").stat().st_size > 10_000
    listed = run("scenarios")
    assert "table1_case1" in listed and "csv_pentagon" in listed
    checked = run("validate", "table1_case1", "csv_pentagon", "--fmu", "x.fmu")
    assert "table1_case1: ok" in checked and "csv_pentagon: ok" in checked
    out = run("run", "csv_pentagon", "--out", "results")
    summary = json.loads((work / "results" / "csv_pentagon" / "summary.json").read_text())
    assert summary["controllers"]["nominal"]["e_rms_cart_mm"] < 1e-3, out
    code = ("import matplotlib, pycontrol\n"
            "result = pycontrol.run('fig7_corner', out='api')\n"
            "print(result.controllers['nominal'].metrics.e_rms_cart_mm, matplotlib.get_backend())\n")
    value, backend = run("-c", code, tool=python).split()
    assert float(value) < 1e-3 and backend == "svg"  # the user's backend is left alone
    assert (work / "api" / "summary.json").exists()
