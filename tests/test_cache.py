"""The content-keyed training cache (issue 9): every input of a training changes its key,
one test per input; a corrupted entry is detected and retrained; scenarios sharing a
training train once; saved networks are refused for another nominal model; the cache's
own atomic, verified entries."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from pycontrol.cache import Cache
from pycontrol.experiment.runner import Session, run_scenario
from pycontrol.experiment.scenario import parse

BASE = {
    "path": {"kind": "circle", "centre": [0.28, 0.12], "radius": 0.02},
    "timing": {"law": "fixed_period", "period": 2.0},
    "plant": {"m2": 2.4, "D1": 0.02, "D2": 0.02},
    "controllers": {"compare": ["nominal", "gnn"]},
    "training": {"path": {"kind": "training_curve", "centre": [0.28, 0.12], "radius": 0.02, "harmonic": 2},
                 "period": 2.0},
}


def scenario(fmu, **changes):
    """BASE with dotted-key ``changes`` (``"training.period": 3.0``)."""
    doc = json.loads(json.dumps(BASE))
    for dotted, value in changes.items():
        *parents, last = dotted.split(".")
        table = doc
        for key in parents:
            table = table.setdefault(key, {})
        table[last] = value
    return parse(doc, source="cache-test.toml", fmu=fmu)


def key(fmu, name="gnn_fc", **changes) -> str:
    from pycontrol.experiment.registry import kind

    return Session(scenario(fmu, **changes), base_dir=Path("."), fmu=fmu).training_request(kind(name).network).key()


@pytest.mark.parametrize("changes", [
    {"plant.m2": 2.5},                                               # plant parameters
    {"plant.v_fric": 2e-3},                                          # ... and the Coulomb smoothing with them
    {"nominal.parameters": {"D1": 0.01}},                            # the nominal model
    {"nominal.sign_smoothing": 0.0},                                 # ... its sgn
    {"training.path": {"kind": "circle", "centre": [0.28, 0.12], "radius": 0.02}},  # the training motion
    {"training.period": 3.0},                                        # its time law
    {"training.motions": [{"path": {"kind": "circle", "centre": [0.29, 0.13], "radius": 0.03}}]},
    {"simulation.hold": 2e-3},                                       # the hold
    {"simulation.hold_rule": "midpoint"},                            # the hold rule
    {"simulation.interface": "ModelExchange"},                       # the FMU interface
    {"training.rounds": 2},                                          # fit options
    {"training.method": "backprop"},
    {"training.z_max_ratio": 30.0},
    {"training.seed": 1},
], ids=lambda c: next(iter(c)))
def test_the_key_changes_with_every_input(fmu, changes):
    assert key(fmu, **changes) != key(fmu)


def test_the_key_changes_with_the_recipe_and_not_with_the_test_motion(fmu):
    assert key(fmu, "gnn_fc") != key(fmu, "gnn_fc_cholesky") != key(fmu, "gnn_nfc")
    assert key(fmu, "gnn_fc", **{"path.radius": 0.025}) == key(fmu, "gnn_fc")  # trained once for any test


def test_the_key_changes_with_the_fmu_bytes(fmu, fmu2):
    from pycontrol.experiment.registry import kind

    requests = [Session(scenario(f), base_dir=Path("."), fmu=f).training_request(kind("gnn").network)
                for f in (fmu, fmu2)]
    assert requests[0].fmu_digest != requests[1].fmu_digest
    assert requests[0].key() != requests[1].key()


def test_the_key_changes_with_the_training_code(fmu, monkeypatch):
    from pycontrol.experiment import stages

    before = key(fmu)
    monkeypatch.setattr(stages, "training_code_version", lambda: "another version")
    assert key(fmu) != before


def test_two_scenarios_sharing_a_training_train_once_and_a_corrupted_entry_is_retrained(fmu, tmp_path):
    cache = Cache(tmp_path / "cache")
    lines = []
    first = run_scenario(scenario(fmu), fmu=fmu, cache=cache, log=lines.append)
    second = run_scenario(scenario(fmu, **{"path.radius": 0.015}), fmu=fmu, cache=cache, log=lines.append)
    assert "gnn" not in first.seconds["cached"] and "gnn" in second.seconds["cached"]
    assert sum(line == "training GNN, gated residual (default)" for line in lines) == 1
    entries = list((tmp_path / "cache" / "networks").glob("*.data.json"))
    assert len(entries) == 1
    # alter the entry: it is reported, removed, trained again, and the result is the same
    data = entries[0].read_bytes()
    entries[0].write_bytes(data.replace(b"0", b"1", 1))
    lines.clear()
    again = run_scenario(scenario(fmu), fmu=fmu, cache=cache, log=lines.append)
    assert any("is unusable" in line and "SHA-256" in line for line in lines), lines
    assert "gnn" not in again.seconds["cached"]
    assert again.summary() == first.summary()
    # truncate it: the same
    entries[0].write_bytes(entries[0].read_bytes()[:100])
    lines.clear()
    run_scenario(scenario(fmu), fmu=fmu, cache=cache, log=lines.append)
    assert any("truncated" in line for line in lines), lines


def test_cache_entries_are_verified_and_never_half_written(tmp_path):
    cache = Cache(tmp_path)
    key = "ab" * 32
    path = cache.put_json("things", key, {"x": [1.5, 2.5]}, record={"made": "here"})
    assert cache.get_json("things", key) == {"x": [1.5, 2.5]}
    assert not list(tmp_path.rglob("*.part"))
    path.write_text(json.dumps({"x": [1.5, 2.6]}))
    messages = []
    assert cache.get_json("things", key, log=messages.append) is None
    assert messages and not path.exists()
    with pytest.raises(ValueError, match="hex digest"):
        cache.put_json("things", "../escape", {})


def test_train_saves_networks_and_a_scenario_refuses_one_for_another_model(fmu_path, tmp_path):
    doc = tmp_path / "s.toml"
    doc.write_text('''
[path]
kind = "circle"
centre = [0.28, 0.12]
radius = 0.02
[timing]
law = "fixed_period"
period = 2.0
[controllers]
compare = ["nominal", "gnn"]
[training]
path = { kind = "training_curve", centre = [0.28, 0.12], radius = 0.02, harmonic = 2 }
period = 2.0
''')
    env_cli = [sys.executable, "-m", "pycontrol"]
    proc = subprocess.run([*env_cli, "train", str(doc), "--out", str(tmp_path / "nets"), "--fmu", str(fmu_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "nets" / "gnn.json").exists()
    uses = doc.read_text().replace('compare = ["nominal", "gnn"]',
                                   'compare = ["nominal", "gnn"]\nnetworks = { gnn = "nets/gnn.json" }')
    (tmp_path / "uses.toml").write_text(uses)
    proc = subprocess.run([*env_cli, "run", str(tmp_path / "uses.toml"), "--out", str(tmp_path / "out"),
                           "--fmu", str(fmu_path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    other = uses.replace("[training]", "[nominal]\nparameters = { m2 = 2.5 }\n[training]")
    (tmp_path / "other.toml").write_text(other)
    proc = subprocess.run([*env_cli, "run", str(tmp_path / "other.toml"), "--out", str(tmp_path / "out2"),
                           "--fmu", str(fmu_path)], capture_output=True, text=True)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    summary = json.loads((tmp_path / "out2" / "other" / "summary.json").read_text())
    assert "trained for another nominal model: m2 = 2.19 (scenario: 2.5)" in summary["controllers"]["gnn"]["error"]
    assert summary["controllers"]["nominal"]["e_rms_cart_mm"] > 0  # the others ran


LOCKED_COMPUTE = """
import sys, time
from pycontrol.cache import Cache
cache, key = Cache(sys.argv[1]), "cd" * 32
with cache.lock("things", key):
    if cache.get_json("things", key) is None:
        with open(sys.argv[2], "a") as log:
            log.write("computed\\n")
        time.sleep(1.0)
        cache.put_json("things", key, {"by": sys.argv[3]})
print(cache.get_json("things", key)["by"])
"""


def test_the_lock_lets_concurrent_processes_compute_an_entry_once(tmp_path):
    import subprocess
    import sys

    log = tmp_path / "computed.txt"
    procs = [subprocess.Popen([sys.executable, "-c", LOCKED_COMPUTE, str(tmp_path / "c"), str(log), name],
                              stdout=subprocess.PIPE, text=True) for name in ("first", "second")]
    outputs = [p.communicate(timeout=120)[0].strip() for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert log.read_text() == "computed\n"  # once, though both started before either wrote
    assert outputs[0] == outputs[1] in ("first", "second")  # and both read the one entry
