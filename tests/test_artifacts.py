"""One loader for every saved artifact kind (pycontrol.control.artifacts): each kind
round-trips exactly; a file of another kind, or a damaged one, is refused with its path
and what it is."""

import json

import numpy as np
import pytest

from pycontrol.control.artifacts import KINDS, load_artifact
from pycontrol.control.ilc import HeldCommandTable
from pycontrol.errors import ContourError
from pycontrol.learning.envelope import Envelope
from pycontrol.learning.network import FEATURES, GaussianNetwork, initial_network
from pycontrol.learning.residual import GatedResidualNetwork, N_REGRESSORS
from pycontrol.model.dynamics import NominalModel


def _examples():
    nominal = NominalModel({"D1": 8.0}, sign_smoothing=1e-3)
    rng = np.random.default_rng(3)
    z = rng.normal(size=(400, 2, len(FEATURES)))
    envelope = Envelope.of(z, FEATURES)
    residual = GatedResidualNetwork(envelope=envelope, regressor_weights=rng.normal(size=(2, N_REGRESSORS)),
                                    regressor_scales=np.ones((2, N_REGRESSORS)),
                                    unit_weights=rng.normal(size=(2, len(FEATURES), 6)),
                                    nominal_parameters=nominal.parameters, sign_smoothing=1e-3)
    table = HeldCommandTable(t=np.arange(5) * 1e-3, u=rng.normal(size=(5, 2)))
    return {"gnn": initial_network(nominal, np.full((2, 5), 0.3)), "residual": residual, "table": table}


def test_every_kind_is_known_to_the_loader():
    from pycontrol.learning.identify import IdentifiedModel

    assert set(KINDS.values()) == {GaussianNetwork, GatedResidualNetwork, HeldCommandTable, IdentifiedModel}


@pytest.mark.parametrize("name", ["gnn", "residual", "table"])
def test_each_kind_round_trips_through_the_one_loader(tmp_path, name):
    artifact = _examples()[name]
    path = artifact.save(tmp_path / f"{name}.json")
    back = load_artifact(path, expect=type(artifact))
    assert type(back) is type(artifact) and back.to_dict() == artifact.to_dict()
    assert back.save(tmp_path / "again.json").read_bytes() == path.read_bytes()


def test_a_file_of_another_kind_is_refused_naming_both(tmp_path):
    path = _examples()["table"].save(tmp_path / "ilc.json")
    with pytest.raises(ContourError) as err:
        load_artifact(path, expect=GaussianNetwork)
    assert str(path) in str(err.value)
    assert "is a ILC command table (pycontrol.ilc_table/1), expected a Gaussian network" in str(err.value)


@pytest.mark.parametrize("damage, message", [
    (lambda text: text[:len(text) // 2], "damaged or not JSON"),
    (lambda text: "[1, 2]", "not a pycontrol artifact"),
    (lambda text: json.dumps({**json.loads(text), "format": "pycontrol.other/9"}), "'pycontrol.other/9' is not a pycontrol artifact"),
    (lambda text: json.dumps({k: v for k, v in json.loads(text).items() if k != "u"}), "malformed ILC command table"),
])
def test_a_damaged_file_is_refused_with_its_path(tmp_path, damage, message):
    path = _examples()["table"].save(tmp_path / "ilc.json")
    path.write_text(damage(path.read_text()))
    with pytest.raises(ContourError, match=message) as err:
        load_artifact(path)
    assert str(path) in str(err.value)


def test_info_of_an_identified_model_shows_its_values_errors_and_what_was_held(tmp_path, capsys):
    """`pycontrol info ident.json`: a row per parameter with its value, nominal value and
    standard error, or why it was held (the values written are the oracle)."""
    from pycontrol.cli import main
    from pycontrol.learning.identify import IdentifiedModel
    from pycontrol.model.dynamics import NominalModel

    nominal = NominalModel().parameters
    values = {**nominal, "m2": 2.61, "D1": 0.0123}
    identified = IdentifiedModel(parameters=values, start=dict(nominal), base=("m2", "D1"),
                                 standard_errors={"m2": 0.004, "D1": 2e-5}, held={"mu_s1": "joint 1 reverses its "
                                 "velocity 0 time(s) in the data"}, trust=("explains the logs to the noise level",))
    path = identified.save(tmp_path / "ident.json")
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    rows = {line.split()[0]: line for line in out.splitlines() if line.startswith("  ") and len(line.split()) > 2}
    assert "2.61" in rows["m2"] and "0.004" in rows["m2"] and "base parameter" in rows["m2"]
    assert "0.0123" in rows["D1"] and "2e-05" in rows["D1"]
    assert "held: joint 1 reverses its velocity 0 time(s)" in rows["mu_s1"]
    assert "entries" not in out and "trust: explains the logs to the noise level" in out
