"""Scenario files: every problem reported at once, naming file and key; exit 2 from the
CLI, never a traceback (issue 5)."""

import subprocess
import sys
from pathlib import Path

import pytest

from pycontrol.experiment.scenario import ScenarioError, load, parse

BROKEN = Path(__file__).parent / "data" / "broken"

#: broken file -> fragments its message must contain (the key and what was expected)
EXPECTED = {
    "missing_key.toml": ["path", "missing required key"],
    "wrong_type.toml": ["path.centre[1]", "'0.20'", "valid number"],
    "negative_radius.toml": ["path.radius = -0.02", "greater than 0"],
    "unknown_key.toml": ["path.radus", "unknown key", "did you mean 'radius'"],
    "bad_toml.toml": ["bad TOML", "line 1"],
    "unreachable_point.toml": ["path:", "(0.35, 0.38)", "beyond l1 + l2", "out of reach"],
    "degenerate_polyline.toml": ["path:", "zero-length segment"],
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_broken_file_is_reported_with_file_and_key(name):
    path = BROKEN / name
    with pytest.raises(ScenarioError) as info:
        load(path)
    text = str(info.value)
    assert str(path) in text
    for fragment in EXPECTED[name]:
        assert fragment in text, (fragment, text)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_cli_validate_exits_2_without_traceback(name):
    proc = subprocess.run([sys.executable, "-m", "pycontrol", "validate", str(BROKEN / name)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr + proc.stdout
    assert name in proc.stderr


def test_every_problem_is_reported_at_once():
    doc = {"path": {"kind": "circle", "centre": [0.3, 0.2], "radius": -1.0, "colour": "red"},
           "timing": {"law": "fixed_period"},
           "plant": {"m2": -1.0, "D3": 1.0},
           "nominal": {"parameters": {"Kp": 1.0}},
           "controllers": {"compare": ["gnn_fc"]}}
    with pytest.raises(ScenarioError) as info:
        parse(doc, source="doc.toml")
    problems = info.value.problems
    assert any("path.radius" in p for p in problems)
    assert any("path.colour" in p and "unknown key" in p for p in problems)
    # the model checks of the valid parts in the same round (issue 22): [plant] is valid itself
    assert any("plant.m2 = -1.0: expected a number > 0" in p for p in problems), problems
    assert any("plant.D3: unknown FMU parameter" in p for p in problems), problems
    doc["path"] = {"kind": "circle", "centre": [0.3, 0.2], "radius": 0.02}
    with pytest.raises(ScenarioError) as info:
        parse(doc, source="doc.toml")
    problems = info.value.problems
    for fragment in ("plant.m2 = -1.0: expected a number > 0", "plant.D3: unknown FMU parameter",
                     "nominal.parameters.Kp: unknown parameter", "timing.period: missing",
                     "training: missing"):
        assert any(fragment in p for p in problems), (fragment, problems)
    assert all(p.startswith("doc.toml: ") for p in problems)


def _fmu_with_description(source: Path, out: Path, edit) -> Path:
    """A copy of the FMU ``source`` whose modelDescription.xml is ``edit(text)``."""
    import zipfile

    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = edit(data.decode()).encode()
            zout.writestr(item, data)
    return out


def test_plant_parameters_are_checked_against_the_fmu_in_use(fmu_path, tmp_path):
    """The names and bounds come from the FMU's modelDescription: another FMU (here one that
    declares m2 <= 3 kg and knows an extra parameter) gives other verdicts."""
    other = _fmu_with_description(fmu_path, tmp_path / "other.fmu", lambda text: text.replace(
        'name="m2" valueReference="12" causality="parameter" variability="tunable"',
        'name="m2" valueReference="12" causality="parameter" variability="tunable" max="3.0"').replace(
        'name="D1"', 'name="D_joint1"'))
    doc = {"path": {"kind": "circle", "centre": [0.3, 0.2], "radius": 0.02},
           "timing": {"law": "fixed_period", "period": 10.0}, "plant": {"m2": 3.5, "D1": 0.1},
           "controllers": {"compare": ["nominal"]}}
    assert parse(doc, source="doc.toml", fmu=fmu_path).plant.parameters == {"m2": 3.5, "D1": 0.1}
    with pytest.raises(ScenarioError) as info:
        parse(doc, source="doc.toml", fmu=other)
    problems = "\n".join(info.value.problems)
    assert "plant.m2 = 3.5: expected a number <= 3" in problems
    assert "plant.D1: unknown FMU parameter" in problems and "D_joint1" in problems
    proc = subprocess.run([sys.executable, "-m", "pycontrol", "validate", "table1_case2", "--fmu", str(other)],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "plant.D1: unknown FMU parameter" in proc.stderr


def test_a_shipped_scenario_is_found_by_name_and_an_unknown_name_is_refused():
    assert load("table1_case1").name == "table1_case1"
    with pytest.raises(ScenarioError, match="no such scenario file, nor a shipped scenario.*table1_case1"):
        load("table1_case9")
