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
    # schema problems are reported first; a schema-valid document gets the model checks
    doc["path"] = {"kind": "circle", "centre": [0.3, 0.2], "radius": 0.02}
    with pytest.raises(ScenarioError) as info:
        parse(doc, source="doc.toml")
    problems = info.value.problems
    for fragment in ("plant.m2 = -1.0: expected a number > 0", "plant.D3: unknown FMU parameter",
                     "nominal.parameters.Kp: unknown parameter", "timing.period: missing",
                     "training: missing"):
        assert any(fragment in p for p in problems), (fragment, problems)
    assert all(p.startswith("doc.toml: ") for p in problems)
