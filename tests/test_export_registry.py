"""``pycontrol export`` for every controller of the registry: each is exported, or refused
in one line naming it (exit code 2, no traceback). On a cheap scenario (a 2 cm circle in
1 s, no [training] table): the model-based controllers are exported; the learned ones are
refused there, for want of a network (their export from a trained network:
tests/test_export.py, ``gnn_fc``); ILC is refused everywhere, its command being a table of
held samples with no continuous form to generate as C.
"""

import pytest

from pycontrol.cli import main
from pycontrol.experiment.registry import REGISTRY

SCENARIO = """\
description = "export test: a 2 cm circle in 1 s"

[path]
kind = "circle"
centre = [0.28, 0.12]
radius = 0.02

[timing]
law = "fixed_period"
period = 1.0

[plant]
D1 = 0.008
D2 = 0.008
mu1 = 0.0008
mu2 = 0.0008

[controllers]
compare = ["taught", "mtd", "nominal"]
"""
FILES = {"ServoArm.fmu", "ServoArm-fmi2.fmu", "Controller.fmu", "Controller-fmi2.fmu", "system.ssp", "export.json",
         "README.txt"}


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenario") / "short_circle.toml"
    path.write_text(SCENARIO)
    return path


@pytest.mark.parametrize("name", list(REGISTRY))
def test_export_writes_or_refuses_every_registry_controller(name, scenario, tmp_path, capsys):
    kind = REGISTRY[name]
    out = tmp_path / "out"
    code = main(["export", str(scenario), "--controller", name, "--out", str(out)])
    err = capsys.readouterr().err
    if kind.learned or kind.repeats:
        assert code == 2
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("pycontrol export: error: "), err
        assert kind.label in lines[0]  # names the controller
        assert "Traceback" not in err
        if kind.repeats:
            assert f"{name}: {kind.label} cannot be exported" in lines[0]
        assert not out.exists()
    else:
        assert code == 0, err
        assert {p.name for p in out.iterdir()} == FILES


def test_gnn_without_its_correction_is_labelled_by_the_model_it_kept():
    """The label says what the held-out decisions kept: the identified model, or the
    nominal one when the identification was not kept (its record absent)."""
    from types import SimpleNamespace

    from pycontrol.experiment.registry import kind
    from pycontrol.model.dynamics import NominalModel

    build = kind("gnn").build
    kept = SimpleNamespace(corrects=False, metadata={"identification": {}}, nominal=NominalModel())
    dropped = SimpleNamespace(corrects=False, metadata={}, nominal=NominalModel())
    assert build(None, kept).label == "GNN: identified model, no correction"
    assert build(None, dropped).label == "GNN: nominal model (identification not kept), no correction"
