"""The plant FMU's build inputs (what keys its cache entry, what the wheel carries) and the
modelDescription builder's start-value rule."""

import tomllib
from pathlib import Path

import pytest

from pycontrol.errors import ModelError
from pycontrol.plant.fmu import build
from pycontrol.plant.fmu.description import Description, Variable, model_description


def test_every_fmu_source_file_keys_the_cached_fmu():
    """The default FMU's cache key (source_digest) reads every C file, header and Python
    module of pycontrol/plant/fmu, and the wheel carries the C ones (package data)."""
    folder = Path(build.__file__).parent
    here = {p for p in folder.iterdir() if p.suffix in (".c", ".h", ".py") and p.name != "__init__.py"}
    assert here <= set(build.code_files())
    pyproject = tomllib.loads((folder.parents[2] / "pyproject.toml").read_text())
    globs = pyproject["tool"]["setuptools"]["package-data"]["pycontrol.plant.fmu"]
    assert all(any(p.match(g) for g in globs) for p in here if p.suffix != ".py")


@pytest.mark.parametrize("causality, variability, initial, start, problem", [
    ("input", "continuous", None, None, "needs a start value"),
    ("parameter", "tunable", None, None, "needs a start value"),
    ("local", "continuous", "exact", None, "needs a start value"),
    ("output", "continuous", "calculated", 1.0, "must not have a start value"),
    ("independent", "continuous", None, 0.0, "must not have a start value"),
])
def test_a_description_breaking_fmi_s_start_rule_is_refused(causality, variability, initial, start, problem):
    """FMI 2.0 sec. 2.2.7: start required for inputs, parameters, initial exact/approx; not
    allowed for the independent variable and calculated ones (checked for both versions)."""
    v = Variable("v", 1, causality, variability, "a variable", initial=initial, start=start)
    d = Description(model_identifier="M", model_name="M", description="", token="{0}", tool="test",
                    variables=(Variable("time", 0, "independent", "continuous", "time", unit="s"), v), outputs=())
    for version in (2, 3):
        with pytest.raises(ModelError, match=problem):
            model_description(d, version)
