"""The package's layering (README, "Layout"; the ``[tool.importlinter]`` contract in
pyproject.toml) holds: ``lint-imports`` finds no import from a lower layer to a higher one,
and the contract is not vacuous (it does catch one)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def lint_imports(root: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` (the executable beside this Python) on the package below ``root``,
    with the contract of this checkout's pyproject.toml."""
    tool = Path(sys.executable).with_name("lint-imports")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([str(tool), "--no-cache", "--no-logo", str(ROOT / "pyproject.toml")], cwd=root, env=env,
                          capture_output=True, text=True, timeout=300)


def test_the_layers_contract_is_kept():
    proc = lint_imports(ROOT)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert "1 kept, 0 broken" in proc.stdout


def test_an_import_against_the_layers_breaks_the_contract(tmp_path):
    """A copy of the package in which motion imports control: the contract names the import."""
    copy = tmp_path / "pycontrol"
    shutil.copytree(ROOT / "pycontrol", copy, ignore=shutil.ignore_patterns("data", "__pycache__", "*.c", "*.h"))
    paths = copy / "motion" / "paths.py"
    paths.write_text(paths.read_text() + "\nimport pycontrol.control.hold  # noqa: E402\n")
    proc = lint_imports(tmp_path)
    assert proc.returncode != 0
    assert "pycontrol.motion is not allowed to import pycontrol.control" in proc.stdout
    assert "pycontrol.motion.paths -> pycontrol.control.hold" in proc.stdout


def test_no_module_imports_itself_back():
    """No import cycle anywhere in the package, lazy (function-level) imports included:
    grimp's graph, the one import-linter builds its contracts on."""
    import grimp

    graph = grimp.build_graph("pycontrol")
    cycles = sorted({tuple(sorted((m, n))) for m in graph.modules for n in graph.find_modules_directly_imported_by(m)
                     if graph.chain_exists(importer=n, imported=m)})
    assert cycles == [], cycles
