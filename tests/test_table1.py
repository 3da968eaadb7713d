"""Table 1 (issue 4), reduced to case 3 (1 s circle) to keep CI short; the full run of
all cases is the project's main job (``python -m pycontrol table1 --json PATH``)."""

import json

import pytest

from pycontrol.cli import main
from pycontrol.table1 import PAPER_TABLE1, TABLE1_CASES, Setup, Table1Error, run_all, run_case


def test_case3_meets_the_goal_and_every_controller_is_scored(fmu):
    case = next(c for c in TABLE1_CASES if c.key == "case3")
    r = run_case(case, Setup(variants=False), fmu=fmu)
    paper = PAPER_TABLE1["case3"]
    assert r.e_fc_mm <= 0.1 * paper["e_fc_mm"]
    assert r.ratio >= paper["ratio"]
    assert set(r.outcomes) == {"taught data", "MTD", "nominal inverse", "GNN untrained", "GNN-NFC", "GNN-FC"}
    m = {k: o.metrics for k, o in r.outcomes.items()}
    # the paper's ranking: taught data worst, then MTD, then the networks
    assert m["taught data"].e_rms_cart_mm > m["MTD"].e_rms_cart_mm > m["GNN-NFC"].e_rms_cart_mm > r.e_fc_mm
    assert max(m["GNN-FC"].torque_use) < 1.0  # no saturation on the test circle
    # the circle's largest joint speed is the paper's V_max (ten times faster in case 3)
    assert abs(r.outcomes["GNN-FC"].run.desired.qd).max() == pytest.approx(paper["v_max"], rel=0.01)


def test_cli_writes_json_report_plots_and_networks(tmp_path, capsys):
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
    assert (folder / "case3_contours.png").stat().st_size > 10_000
    assert (folder / "case3_errors.png").stat().st_size > 10_000
    assert (folder / "networks" / "case3_gnn-fc.json").exists()
    out = capsys.readouterr().out
    assert "case3" in out and "0.0473" in out  # our numbers beside the paper's


def test_unknown_case_is_refused(capsys):
    with pytest.raises(Table1Error, match=r"unknown case\(s\) \['case9'\]"):
        run_all(cases=("case9",))
    assert main(["table1", "--json", "/tmp/never.json", "--cases", "case9"]) == 2
    assert "unknown case" in capsys.readouterr().err
