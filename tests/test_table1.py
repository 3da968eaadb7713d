"""Table 1 (issue 4), reduced to case 3 (1 s circle) to keep CI short; the full run of
all cases is the project's main job (``python -m pycontrol table1 --json PATH``). The
oracle is the paper's own Table 1, each figure in the direction the paper claims (below)."""

import json
import shutil

import numpy as np
import pytest

from pycontrol.cli import main
from pycontrol.experiment.table1 import PAPER_TABLE1, Table1Error, run_all
from tools import shared_training

pytestmark = shared_training("table1_case3")  # case 3's trainings: one worker trains them


@pytest.fixture(scope="module")
def case3(fmu, cache):
    return run_all(fmu=fmu, cache=cache, parts=("table1",), keys=("case3",), variants=False).table1[0]


#: Table 1 of the paper, case 3, copied from the paper itself (not from PAPER_TABLE1):
#: V_max [rad/s], D1 = D2 [N.m.s/rad], mu1 = mu2 [N.m], E_fc, E_nfc [mm], E_nfc / E_fc.
PAPER_CASE3 = {"v_max": 0.720, "D": 0.0080, "mu": 0.0008, "e_fc_mm": 0.0473, "e_nfc_mm": 0.1154, "ratio": 2.440}
#: GNN-FC's bound [mm]. In Table 1's simulations the plant is the nominal model, so the
#: nominal inverse is the exact inverse: 5.2e-5 mm on this 1 s circle (the hold and the
#: integration's floor, checked in test_runner.py). The bound allows the trained network
#: about twice that, and is 470 x below the paper's 0.0473 mm.
E_FC_MAX_MM = 1e-4


def test_the_codes_paper_figures_are_the_papers():
    assert {k: PAPER_TABLE1["case3"][k] for k in ("v_max", "e_fc_mm", "e_nfc_mm", "ratio")} == \
        {k: PAPER_CASE3[k] for k in ("v_max", "e_fc_mm", "e_nfc_mm", "ratio")}


def test_case3_meets_the_goal_and_every_controller_is_scored(case3):
    """Each figure against the paper's, in the direction the paper claims: GNN-FC within
    E_FC_MAX_MM; GNN-NFC no worse than the paper's GNN-NFC; and the paper's ratio
    E_nfc / E_fc (what friction compensation buys) a lower bound on ours. Bounding E_nfc
    keeps the ratio from being met by a GNN-NFC that got worse."""
    m = {name: c.metrics for name, c in case3.result.controllers.items()}
    assert set(m) == {"taught", "mtd", "nominal", "gnn_untrained", "gnn_nfc", "gnn_fc"}
    e_fc, e_nfc, nominal = m["gnn_fc"].e_rms_cart_mm, m["gnn_nfc"].e_rms_cart_mm, m["nominal"].e_rms_cart_mm
    print(f"case 3: E_fc {e_fc:.3g} mm, E_nfc {e_nfc:.3g} mm (ratio {e_nfc / e_fc:.3g}), nominal inverse "
          f"{nominal:.3g} mm; paper: {PAPER_CASE3}")
    assert case3.e_fc_mm == e_fc and case3.e_nfc_mm == e_nfc
    assert nominal < E_FC_MAX_MM  # the exact-inverse floor lies below the bound, or nothing could meet it
    assert e_fc <= E_FC_MAX_MM
    assert e_nfc <= PAPER_CASE3["e_nfc_mm"]
    assert e_nfc / e_fc >= PAPER_CASE3["ratio"]
    # the paper's ranking: taught data worst, then MTD, then the networks
    assert m["taught"].e_rms_cart_mm > m["mtd"].e_rms_cart_mm > e_nfc > e_fc
    assert max(m["gnn_fc"].torque_use) < 1.0  # no saturation on the test circle
    # the circle's largest joint speed is the paper's V_max (ten times faster in case 3)
    assert case3.v_max == pytest.approx(PAPER_CASE3["v_max"], rel=0.01)


def _e_rms_mm(csv_path) -> float:
    """The paper's E_rms on (x, y), from a saved run with NumPy (docs/paper-notes.md#e-rms)."""
    head = csv_path.read_text().splitlines()[0].split(",")
    data = np.loadtxt(csv_path, delimiter=",", skiprows=1)
    col = {name.split("[")[0]: data[:, i] for i, name in enumerate(head)}
    return float(np.sqrt(np.sum((col["x_d"] - col["x"]) ** 2 + (col["y_d"] - col["y"]) ** 2) / (2 * len(data))) * 1e3)


def test_cli_writes_json_report_and_the_case_outputs(tmp_path, capsys):
    path = tmp_path / "out" / "table1.json"
    assert main(["table1", "--json", str(path), "--cases", "case3", "--no-variants"]) == 0
    data = json.loads(path.read_text())
    case = data["case3"]
    for key in ("e_fc_mm", "e_nfc_mm", "ratio"):
        assert isinstance(case[key], float)
    for metrics in case["controllers"].values():
        assert {"e_rms_cart_mm", "e_rms_joint_rad", "contour_err_max_mm"} <= set(metrics)
    assert case["goal"]["e_fc_met"] and case["goal"]["ratio_met"]
    folder = path.parent
    assert (folder / "table1.txt").read_text().startswith("Table 1")
    for png in ("contour.png", "error.png", "torque.png"):
        assert (folder / "case3" / png).stat().st_size > 10_000
    assert (folder / "case3" / "networks" / "gnn_fc.json").exists()
    summary = json.loads((folder / "case3" / "summary.json").read_text())
    assert summary["controllers"]["gnn_fc"]["e_rms_cart_mm"] == case["e_fc_mm"]
    # the printed table's case 3 row: the paper's figures, and ours as recomputed from the
    # saved CSVs, each to the digits printed (3 significant: rel 5e-3)
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("case3 ")]
    assert len(rows) == 1, out[-3000:]
    left, paper, ours, goal = (part.split() for part in rows[0].split("|"))
    e_fc, e_nfc = _e_rms_mm(folder / "case3" / "gnn_fc.csv"), _e_rms_mm(folder / "case3" / "gnn_nfc.csv")
    assert [float(v) for v in left[1:]] == pytest.approx(
        [case["v_max"], PAPER_CASE3["D"], PAPER_CASE3["mu"]], rel=5e-3)
    assert [float(v) for v in paper] == [PAPER_CASE3["e_fc_mm"], PAPER_CASE3["e_nfc_mm"], PAPER_CASE3["ratio"]]
    assert [float(v) for v in ours] == pytest.approx([e_fc, e_nfc, e_nfc / e_fc], rel=5e-3)
    assert goal == ["met"]


def test_unknown_case_or_part_is_refused_before_running(capsys, tmp_path):
    with pytest.raises(Table1Error, match=r"unknown case\(s\) \['case9'\]"):
        run_all(keys=("case9",))
    with pytest.raises(Table1Error, match=r"unknown part\(s\) \['fig8'\]"):
        run_all(parts=("fig8",))
    assert main(["table1", "--json", str(tmp_path / "never.json"), "--cases", "case9"]) == 2
    assert "unknown case" in capsys.readouterr().err
    assert main(["table1", "--json", str(tmp_path / "never.json"), "--scenarios", str(tmp_path)]) == 2
    assert "table1_case1.toml" in capsys.readouterr().err
    assert not (tmp_path / "never.json").exists()


def test_worker_processes_give_the_same_report_as_one_process(fmu_path, cache, tmp_path):
    """Two worker processes (cases handed out longest first, trainings shared through the
    cache's locks) report the same bits as one process, and write each case's outputs."""
    keys = ("case3", "fig9_viscous")
    alone = run_all(fmu=fmu_path, cache=cache, keys=keys, variants=False, jobs=1)
    lines = []
    parallel = run_all(fmu=fmu_path, cache=cache, keys=keys, variants=False, jobs=2, out=tmp_path, log=lines.append)
    assert parallel.to_dict() == alone.to_dict()
    assert sorted(line.split(":")[0] for line in lines) == sorted(keys) and all("done at" in x for x in lines)
    report = parallel.to_dict()
    for key, entry in (("case3", report["case3"]), ("fig9_viscous", report["fig9"]["fig9_viscous"])):
        summary = json.loads((tmp_path / key / "summary.json").read_text())
        assert summary["controllers"] == entry["controllers"]
    written = parallel.write(tmp_path / "table1.json")
    assert all(p.exists() for p in written) and (tmp_path / "case3" / "contour.png") in written
    with pytest.raises(Table1Error, match="jobs"):
        run_all(keys=keys, jobs=0)


def test_from_an_empty_cache_workers_train_ahead_once_and_match_one_process(fmu_path, cache, tmp_path):
    """With two workers and an empty cache, every training the cases need is a stage of its
    own, listed once (case 3 and Fig. 9 share none; each case's FC and NFC networks), run
    ahead of the cases; afterwards none is left to compute. One process training everything
    itself, in another empty cache, reports the same bits."""
    from pycontrol.cache import Cache
    from pycontrol.experiment import scenario
    from pycontrol.experiment.table1 import TABLE1, _stages
    from pycontrol.resources import scenario_dir

    keys = ("case3", "fig9_viscous")
    caches = {}
    for jobs in (2, 1):
        caches[jobs] = Cache(tmp_path / f"cache-{jobs}")
        if (cache.root / "kernels").is_dir():  # compiled kernels are not what this test is about
            shutil.copytree(cache.root / "kernels", caches[jobs].root / "kernels")
    loaded = {key: scenario.load(scenario_dir() / f"{TABLE1.get(key, key)}.toml") for key in keys}
    ahead = _stages(loaded, list(keys), folder=scenario_dir(), fmu=fmu_path, cache=caches[2])
    assert sorted(ahead) == sorted((key, name) for key in keys for name in ("gnn_nfc", "gnn_fc"))
    parallel = run_all(fmu=fmu_path, cache=caches[2], keys=keys, variants=False, jobs=2)
    assert _stages(loaded, list(keys), folder=scenario_dir(), fmu=fmu_path, cache=caches[2]) == []
    alone = run_all(fmu=fmu_path, cache=caches[1], keys=keys, variants=False, jobs=1)
    assert parallel.to_dict() == alone.to_dict()


def test_trainings_that_fail_ahead_are_recorded_for_their_controllers_and_the_cases_go_on(fmu_path, tmp_path):
    """Training stages the toolkit refuses (here: training curves run in 0.05 s leave one
    unsaturated pattern) do not stop the run: each case meets the same error and records it
    for that controller; the model-based controllers are scored."""
    import re

    from pycontrol.cache import Cache
    from pycontrol.resources import scenario_dir

    folder = tmp_path / "scenarios"
    folder.mkdir()
    keys = ("case3", "fig9_viscous")
    for stem in ("table1_case3", "fig9_viscous"):
        text = (scenario_dir() / f"{stem}.toml").read_text()
        head, training = text.split("\n[training]\n")
        training, count = re.subn(r"^period = [0-9.]+$", "period = 0.05", training, flags=re.M)
        assert count == 1
        (folder / f"{stem}.toml").write_text(head + "\n[training]\n" + training)
    report = run_all(scenario_dir=folder, fmu=fmu_path, cache=Cache(tmp_path / "cache"), keys=keys,
                     variants=False, jobs=2)
    for case in (report.table1[0], report.fig9[0]):
        controllers = case.result.controllers
        for name in ("gnn_nfc", "gnn_fc"):
            assert "teaching pattern(s) (unsaturated)" in controllers[name].error
        assert controllers["mtd"].error is None and controllers["mtd"].metrics.e_rms_cart_mm > 0
