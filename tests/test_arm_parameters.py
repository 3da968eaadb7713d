"""docs/arm-parameters.md is the table the Modelica source gives (issue 22: the defaults
were nowhere in the docs); regenerate it as pycontrol.plant.modelica.parameters_markdown
says when this fails."""

from pathlib import Path

from pycontrol.plant.modelica import load_model, parameters_markdown

DOC = Path(__file__).resolve().parent.parent / "docs" / "arm-parameters.md"


def test_the_committed_table_is_the_one_the_modelica_source_gives():
    assert DOC.read_text() == parameters_markdown()


def test_the_table_has_every_parameter_with_its_default():
    text = DOC.read_text()
    for v in load_model().parameters:
        row = next(line for line in text.splitlines() if line.startswith(f"| `{v.name}` |"))
        assert f" {v.start:g} " in row and v.description in row
    assert "| `m1` | kg | 2.86 | > 0 |" in text and "| `l2` | m | 0.215 | > 0 |" in text
