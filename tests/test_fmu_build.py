"""The plant FMU's build inputs: what keys its cache entry and what the wheel carries."""

import tomllib
from pathlib import Path

from pycontrol.plant.fmu import build


def test_every_fmu_source_file_keys_the_cached_fmu():
    """The default FMU's cache key (source_digest) reads every C file, header and Python
    module of pycontrol/plant/fmu, and the wheel carries the C ones (package data)."""
    folder = Path(build.__file__).parent
    here = {p for p in folder.iterdir() if p.suffix in (".c", ".h", ".py") and p.name != "__init__.py"}
    assert here <= set(build.code_files())
    pyproject = tomllib.loads((folder.parents[2] / "pyproject.toml").read_text())
    globs = pyproject["tool"]["setuptools"]["package-data"]["pycontrol.plant.fmu"]
    assert all(any(p.match(g) for g in globs) for p in here if p.suffix != ".py")
