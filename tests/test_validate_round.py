"""One `pycontrol validate` reports every problem, and forecasts saturation (issue 22):
the schema's errors and the model checks of the valid parts together, every geometric
problem, millimetres said once, keys the time law ignores, and the torque a fixed-period
or raw trajectory needs against the plant's limits (checked against the tests' own
inverse dynamics, tests/arm_oracle.py)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import arm_oracle

DATA = Path(__file__).parent / "data" / "broken"


def _validate(*files, cwd=None):
    proc = subprocess.run([sys.executable, "-m", "pycontrol", "validate", *map(str, files)],
                          capture_output=True, text=True, cwd=cwd)
    assert "Traceback" not in proc.stdout + proc.stderr, proc.stderr
    return proc


def test_the_four_mistakes_of_the_issue_are_reported_by_one_validate():
    proc = _validate(DATA / "four_mistakes.toml")
    assert proc.returncode == 2
    lines = proc.stderr.splitlines()

    def line(fragment):
        found = [text for text in lines if fragment in text]
        assert found, (fragment, proc.stderr)
        return found[0]

    assert "did you mean 'v_s'?" in line("limits.v_S: unknown key")
    assert "did you mean 'gnn_fc'?" in line("controllers.compare[1] = 'gnn-fc'")
    assert "expected a number > 0" in line("plant.m2 = -2.19")
    assert "did you mean 'mu1'?" in line("plant.mu_1: unknown FMU parameter")


def _scenario(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_newcomers_mistakes_are_all_said_in_one_round_each_once_on_the_key_written(tmp_path):
    """An unreachable corner in a path the schema refuses (no corner rule), a negative plant
    friction the nominal model inherits, another tool's word for a time law, and a circle
    in millimetres: every one in one `validate`, each once, on the key the user wrote. The
    reach of (0.52, 0.085) m against l1 + l2 = 0.465 m (the shipped arm) is the oracle."""
    (tmp_path / "a.toml").write_text(
        '[path]\nkind = "polyline"\npoints = [[0.30, 0.10], [0.52, 0.085], [0.30, 0.20]]\n'
        '[timing]\nlaw = "minimum_time"\n[plant]\nD1 = -0.016\n[controllers]\ncompare = ["nominal"]\n')
    (tmp_path / "mm.toml").write_text('[path]\nkind = "circle"\ncentre = [280.0, 140.0]\nradius = 20.0\n')
    proc = _validate(tmp_path / "a.toml", tmp_path / "mm.toml")
    assert proc.returncode == 2
    lines = proc.stderr.splitlines()
    assert np.hypot(0.52, 0.085) > 0.25 + 0.215
    for fragment in ("path.corner: missing required key", "point (0.52, 0.085) m", "(did you mean 'optimal'?)",
                     "plant.D1 = -0.016", "mm.toml: path: the path looks like millimetres"):
        assert sum(fragment in x for x in lines) == 1, (fragment, proc.stderr)
    assert not any("nominal" in x and "D1" in x for x in lines), proc.stderr
    assert len(lines) == 5, proc.stderr


def test_a_path_alone_is_a_scenario_that_validates_and_runs(tmp_path, fmu_path):
    """The defaults of a minimal scenario (a path only) hold on their own: the minimum-time
    law, and without a [training] table the paper's controllers that need none."""
    (tmp_path / "p.toml").write_text('[path]\nkind = "circle"\ncentre = [0.28, 0.14]\nradius = 0.02\n')
    proc = _validate(tmp_path / "p.toml")
    assert proc.returncode == 0, proc.stderr
    assert "optimal; taught, mtd, nominal" in proc.stdout
    run = subprocess.run([sys.executable, "-m", "pycontrol", "run", str(tmp_path / "p.toml"), "--out",
                          str(tmp_path / "out"), "--fmu", str(fmu_path), "-q"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "out" / "p" / "summary.json").is_file()


def test_a_corner_out_of_reach_and_a_corner_arc_that_does_not_fit_are_both_listed(tmp_path):
    path = _scenario(tmp_path, """
[path]
kind = "polyline"
points = [[0.350, 0.100], [0.410, 0.150], [0.280, 0.300], [0.350, 0.380]]
corner = { eps_max = 0.05 }
[timing]
law = "optimal"
[controllers]
compare = ["nominal"]
""")
    proc = _validate(path)
    assert proc.returncode == 2
    assert "(0.35, 0.38)" in proc.stderr and "out of reach" in proc.stderr
    assert "corner arcs need" in proc.stderr


def test_a_csv_in_millimetres_is_said_to_be_in_one_line(tmp_path):
    points = np.array([[0.30, 0.10], [0.32, 0.22], [0.20, 0.30], [0.15, 0.20], [0.20, 0.12]]) * 1e3
    np.savetxt(tmp_path / "mm.csv", points, delimiter=",", header="x,y", comments="")
    path = _scenario(tmp_path, """
[path]
kind = "csv"
file = "mm.csv"
corner = { eps_max = 0.0005 }
[timing]
law = "paper"
[controllers]
compare = ["nominal"]
""")
    proc = _validate(path)
    assert proc.returncode == 2
    lines = [text for text in proc.stderr.splitlines() if text.strip()]
    assert len(lines) == 1 and "millimetres" in lines[0] and "out of reach" not in lines[0], proc.stderr


def test_keys_the_time_law_ignores_are_warned_about(tmp_path):
    optimal = _scenario(tmp_path, """
[path]
kind = "circle"
centre = [0.30, 0.20]
radius = 0.02
[timing]
law = "optimal"
period = 3.0
[controllers]
compare = ["nominal"]
""", "optimal.toml")
    fixed = _scenario(tmp_path, """
[path]
kind = "circle"
centre = [0.30, 0.20]
radius = 0.02
[timing]
law = "fixed_period"
period = 10.0
[limits]
v_s = 0.1
acceleration = 2.0
[controllers]
compare = ["nominal"]
""", "fixed.toml")
    proc = _validate(optimal, fixed)
    assert proc.returncode == 0, proc.stderr
    assert "optimal.toml: warning: timing.period = 3.0: ignored by law = 'optimal'" in proc.stderr
    assert "fixed.toml: warning: limits.v_s = 0.1: ignored by law = 'fixed_period'" in proc.stderr
    assert "fixed.toml: warning: limits.acceleration = 2.0: ignored" in proc.stderr
    assert "tau_max" not in proc.stderr  # the plant's saturation: used by every law


SHORT = """
[path]
kind = "circle"
centre = [0.30, 0.20]
radius = 0.02
[timing]
law = "fixed_period"
period = {period}
[limits]
tau_max = [2.0, 1.0]
{extra}
[controllers]
compare = ["nominal"]
"""


def _oracle_torque_ratio(period: float) -> np.ndarray:
    """Peak |torque| / tau_max per joint of the 2 cm circle at (0.3, 0.2) m in ``period``
    at constant speed, by hand: inverse kinematics (elbow q2 > 0, as the shipped circles),
    derivatives by central differences, eq. 12 of the tests' oracle."""
    p = arm_oracle.params()
    l1, l2 = p["l1"], p["l2"]
    t = np.linspace(0.0, period, 4001)
    h = 1e-5

    def joints(time):
        phi = 2 * np.pi * time / period
        x, y = 0.30 + 0.02 * np.cos(phi), 0.20 + 0.02 * np.sin(phi)
        q2 = np.arccos((x * x + y * y - l1 * l1 - l2 * l2) / (2 * l1 * l2))
        q1 = np.arctan2(y, x) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
        return np.stack([q1, q2], axis=-1)

    q = joints(t)
    qd = (joints(t + h) - joints(t - h)) / (2 * h)
    qdd = (joints(t + h) - 2 * q + joints(t - h)) / h ** 2
    tau = np.array([arm_oracle.inverse(p, q[k], qd[k], qdd[k])["torque"] for k in range(t.size)])
    return np.abs(tau).max(axis=0) / np.array([p["tau_max1"], p["tau_max2"]])


def test_a_fixed_period_far_too_short_is_refused_naming_the_joint_and_the_torque_ratio(tmp_path):
    ratio = _oracle_torque_ratio(0.2)
    assert ratio.min() > 2  # both joints, far beyond their limits
    proc = _validate(_scenario(tmp_path, SHORT.format(period=0.2, extra="")))
    assert proc.returncode == 2
    for j in (1, 2):
        found = [text for text in proc.stderr.splitlines() if f"torque limit of joint {j}" in text]
        assert found and "error" in found[0], proc.stderr
        said = float(found[0].split("needs ")[1].split(" x ")[0])
        assert said == pytest.approx(ratio[j - 1], rel=0.02), (said, ratio)
    # the scenario may ask to run it anyway: a warning, exit 0
    proc = _validate(_scenario(tmp_path, SHORT.format(period=0.2, extra='saturation = "warn"'), "warn.toml"))
    assert proc.returncode == 0 and "warning: timing.law = 'fixed_period'" in proc.stderr, proc.stderr
    # a period the motors can follow: nothing said
    assert _oracle_torque_ratio(10.0).max() < 1
    proc = _validate(_scenario(tmp_path, SHORT.format(period=10.0, extra=""), "slow.toml"))
    assert proc.returncode == 0 and "torque limit" not in proc.stderr, proc.stderr


def test_the_raw_corners_of_fig7_are_forecast_to_saturate():
    proc = _validate("fig7_corner_raw")  # limits.saturation = "warn": it runs, saying so
    assert proc.returncode == 0
    assert "warning: timing.law = 'raw'" in proc.stderr and "torque limit of joint 1" in proc.stderr


def test_the_help_documents_the_exit_codes_of_every_command():
    from pycontrol.cli import EXIT_CODES, _parser

    commands = _parser()._subparsers._group_actions[0].choices
    for name, sub in commands.items():
        assert f"\n  {name} " in EXIT_CODES, name
        assert sub.epilog and sub.epilog.startswith("exit codes: ") and " 0 " in sub.epilog + " ", name
    assert "SATURATED" in EXIT_CODES and "limits.saturation" in EXIT_CODES
