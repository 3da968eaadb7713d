"""The Python API mirrors the CLI (issue 19): the top-level functions, an explicit cache
object passed to everything (the compiled kernels included, without ``os.environ``),
scenarios that keep their folder, results as structured arrays with ``write_csv``, type
hints checked by mypy."""

from __future__ import annotations

import inspect
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pycontrol

ROOT = Path(__file__).resolve().parents[1]
FUNCTIONS = ["load_scenario", "validate", "run", "train", "identify", "export", "simulate", "sweep"]


def test_import_is_fast_and_lazy():
    code = "import sys, pycontrol; print(sorted(m for m in ('numpy', 'casadi', 'pydantic', 'fmpy') if m in sys.modules))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_the_api_mirrors_the_cli_with_type_hints():
    assert set(FUNCTIONS) | {"Cache", "DEFAULT_CACHE"} <= set(pycontrol.__all__)
    from pycontrol.cache import Cache

    assert pycontrol.Cache is Cache
    for name in FUNCTIONS:
        function = getattr(pycontrol, name)
        signature = inspect.signature(function)
        assert signature.return_annotation is not inspect.Signature.empty, name
        for parameter in signature.parameters.values():
            assert parameter.annotation is not inspect.Parameter.empty, (name, parameter.name)
        if name not in ("simulate", "load_scenario"):
            assert signature.parameters["cache"].default is pycontrol.DEFAULT_CACHE, name
        assert function.__doc__, name


def test_cache_arguments():
    from pycontrol import _cache

    assert _cache(pycontrol.DEFAULT_CACHE).root == pycontrol.Cache().root
    assert _cache(None) is None
    assert _cache("/tmp/x").root == Path("/tmp/x")
    with pytest.warns(DeprecationWarning):
        assert _cache("default").root == pycontrol.Cache().root
    with pytest.raises(TypeError):
        _cache(3)


def _csv_scenario(tmp_path: Path) -> Path:
    folder = tmp_path / "scenarios"
    (folder / "data").mkdir(parents=True)
    shutil.copy(ROOT / "scenarios" / "data" / "pentagon.csv", folder / "data" / "pentagon.csv")
    text = (ROOT / "scenarios" / "csv_pentagon.toml").read_text()
    (folder / "pentagon.toml").write_text(text.replace('compare = ["taught", "mtd", "nominal"]',
                                                       'compare = ["nominal"]'))
    return folder / "pentagon.toml"


def test_a_loaded_scenario_keeps_its_folder_and_run_uses_it(fmu_path, tmp_path, monkeypatch):
    from pycontrol.errors import ContourError

    file = _csv_scenario(tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    loaded = pycontrol.load_scenario(file, fmu=fmu_path, set={"limits.v_s": 0.15})
    assert loaded.base_dir == file.parent.resolve() and loaded.limits.v_s == 0.15
    result = pycontrol.run(loaded, fmu=fmu_path)
    assert result.controllers["nominal"].ok
    # a bare Scenario object is resolved against base_dir, the current folder by default
    with pytest.raises((ContourError, OSError), match="pentagon.csv"):
        pycontrol.run(loaded.scenario, fmu=fmu_path)
    again = pycontrol.run(loaded.scenario, fmu=fmu_path, base_dir=file.parent)
    assert again.summary() == result.summary()

    arrays = result.as_array()
    table = arrays["nominal"]
    assert table.dtype.names[:3] == ("time", "u1", "u2") and {"q1", "x", "y", "x_d"} <= set(table.dtype.names)
    assert np.all(np.diff(table["time"]) > 0)
    files = result.write_csv(tmp_path / "csv")
    back = np.genfromtxt(files[0], delimiter=",", names=True)
    assert np.array_equal(back["q1rad"], table["q1"])
    try:
        import pandas  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="as_array"):
            result.to_dataframe()
    else:
        assert len(result.to_dataframe()) == len(table)


def test_simulate_returns_a_table(fmu_path, tmp_path):
    table = pycontrol.simulate(fmu_path, stop_time=0.2, start_values={"q1_0": 0.05})
    assert table.names[0] == "time" and abs(table["q1"][0] - 0.05) < 1e-12
    assert isinstance(table.as_array(), np.ndarray) and table.as_array().dtype.names == table.names
    table.write_csv(tmp_path / "r.csv")
    from fmpy.util import read_csv

    assert np.array_equal(read_csv(str(tmp_path / "r.csv"))["q1"], table["q1"])


def test_the_cache_object_reaches_the_compiled_kernels_without_the_environment(fmu_path, tmp_path):
    """A fresh process (the kernels are loaded once per process): cache=Cache(B) puts the
    kernels in B while $PYCONTROL_CACHE names A, and leaves the environment alone."""
    a, b = tmp_path / "a", tmp_path / "b"
    code = f"""
import os, pycontrol
pycontrol.run({str(_csv_scenario(tmp_path))!r}, fmu={str(fmu_path)!r}, cache=pycontrol.Cache({str(b)!r}))
assert os.environ["PYCONTROL_CACHE"] == {str(a)!r}
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                          env={**os.environ, "PYCONTROL_CACHE": str(a), "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert list((b / "kernels").glob("*.so")) and list((b / "dynamics").glob("*.json"))
    assert not (a / "kernels").exists()


def test_mypy_on_the_public_api():
    """mypy (pinned in the test extra) on the API and CLI modules, at the level their
    hints hold: the functions' annotations checked, the library's untyped modules followed
    silently."""
    api = pytest.importorskip("mypy.api")
    files = [str(ROOT / "pycontrol" / name) for name in ("__init__.py", "cli", "plant/table.py",
                                                         "plant/fmpy_run.py", "experiment/overrides.py")]
    out, err, status = api.run(["--config-file", str(ROOT / "pyproject.toml"), "--no-incremental",
                                "--cache-dir", os.devnull, *files])
    assert status == 0, out + err


def test_validate_and_export_through_the_api(fmu_path, tmp_path):
    from pycontrol.experiment.scenario import ScenarioError

    file = _csv_scenario(tmp_path)
    with pytest.raises(ScenarioError, match="bogus"):
        pycontrol.validate(file, set={"bogus.key": 1}, fmu=fmu_path)
    loaded = pycontrol.validate(file, fmu=fmu_path)
    export = pycontrol.export(loaded, tmp_path / "export", controller="nominal", fmu=fmu_path, cache=None)
    assert export.controller == "nominal" and export.files["system"].is_file()
    assert export.files["plant"].read_bytes() == fmu_path.read_bytes()


def test_export_stays_the_function_when_the_subpackage_is_imported():
    import pycontrol.export.system  # noqa: F401  (the import system sets pycontrol.export)
    from pycontrol.export import system

    assert callable(pycontrol.export) and pycontrol.export.__name__ == "export"
    assert system.__name__ == "pycontrol.export.system" and sys.modules["pycontrol.export"].__name__ == "pycontrol.export"
