"""Controllers behind one interface and their hold treatment (issue 4)."""

import numpy as np
import pytest

from pycontrol.control import controllers as ctl
from pycontrol.control.drive import drive
from pycontrol.model.dynamics import PAPER_PARAMETERS, NominalModel
from pycontrol.learning.network import initial_network
from pycontrol.experiment.metrics import run_metrics
from pycontrol.motion.paths import Circle
from pycontrol.motion.trajectory import fixed_period

CIRCLE = fixed_period(Circle((0.28, 0.12), 0.02), period=10.0)
SMALL_FRICTION = {"D1": 0.008, "D2": 0.008, "mu1": 0.0008, "mu2": 0.0008}


def test_hold_rule_is_applied_alike_to_every_controller():
    """u[k] is the continuous command at t_k (start), at t_k + dt/2 (midpoint), or its
    3-node Gauss average over the hold: checked on taught data, whose continuous command
    is q_d itself, against the trajectory evaluated directly."""
    dt = 1e-3
    for hold, expected in (("start", lambda t: CIRCLE(t).q),
                           ("midpoint", lambda t: CIRCLE(t + dt / 2).q),
                           ("average", lambda t: sum(w * CIRCLE(t + c * dt).q for c, w in
                                                     ((0.5 - np.sqrt(15) / 10, 5 / 18), (0.5, 8 / 18),
                                                      (0.5 + np.sqrt(15) / 10, 5 / 18))))):
        command = ctl.TaughtData().command(CIRCLE, dt=dt, hold=hold)
        t = command.t[:-1]  # the last hold is clamped to the trajectory's end
        np.testing.assert_allclose(command.u[:-1], expected(t), atol=1e-14)
        assert command.t[1] - command.t[0] == pytest.approx(dt) and command.t[-1] == pytest.approx(10.0)


@pytest.mark.parametrize("hold, low, high", [("start", None, None), ("midpoint", 0, 1e-4),
                                             ("average", 0, 1e-4)])
def test_hold_error_floor_with_the_exact_inverse(fmu, hold, low, high):
    """Plant = nominal model, exact inverse dynamics: evaluated at t_k the held command is
    half a period late, so the tool lags by v dt/2 along the circle, E_rms = v dt/2/sqrt(2)
    (the paper's formula on a constant error vector); mid-hold evaluation removes it."""
    run = drive(ctl.NominalInverse(NominalModel(SMALL_FRICTION, sign_smoothing=1e-3)), CIRCLE,
                    params=SMALL_FRICTION, fmu=fmu, hold=hold)
    e = run_metrics(run, tau_max=(2.0, 1.0)).e_rms_cart_mm
    if hold == "start":
        speed = 2 * np.pi * 0.02 / 10.0
        assert e == pytest.approx(speed * 0.5e-3 / np.sqrt(2) * 1e3, rel=0.03)
    else:
        assert low <= e < high


def test_drive_starts_the_plant_on_the_trajectory(fmu):
    run = drive(ctl.TaughtData(), CIRCLE, fmu=fmu)
    s = CIRCLE(np.array([0.0]))
    np.testing.assert_allclose(run.result.q[0], s.q[0], atol=1e-15)
    np.testing.assert_allclose(run.result.qd[0], s.qd[0], atol=1e-15)
    with pytest.raises(ctl.ControllerError, match=r"must not set the initial state \['q1_0'\]"):
        drive(ctl.TaughtData(), CIRCLE, params={"q1_0": 0.0}, fmu=fmu)


def test_midpoint_samples_hold_the_same_command(fmu):
    run = drive(ctl.TaughtData(), CIRCLE, fmu=fmu, substeps=2)
    np.testing.assert_allclose(run.midpoints.t, run.result.t[:-1] + 0.5e-3)
    np.testing.assert_array_equal(run.midpoints.u, run.result.u[:-1])
    plain = drive(ctl.TaughtData(), CIRCLE, fmu=fmu)
    np.testing.assert_allclose(plain.result.q, run.result.q, atol=1e-10)  # sub-steps change nothing


def test_mtd_is_the_per_joint_linear_servo_inverse():
    """By hand from the paper's parameters: u = q + qd/Kp + M_own qdd/(Kp Kv Kt)."""
    p = PAPER_PARAMETERS
    m1 = (p["k1"] ** 2 * p["JM1"] + p["m1"] * p["lg1"] ** 2 + p["m2"] * (p["l1"] ** 2 + p["lg2"] ** 2)
          + p["m1"] * p["l1"] ** 2 / 3 + p["m2"] * p["l2"] ** 2 / 3)
    m2 = p["k2"] ** 2 * p["JM2"] + p["m2"] * p["lg2"] ** 2 + p["m2"] * p["l2"] ** 2 / 3
    q, qd, qdd = np.array([[0.3, 1.7]]), np.array([[0.05, -0.07]]), np.array([[0.02, 0.04]])
    expected = q + qd / 25.0 + np.array([[m1 / (25 * 150 * 0.104), m2 / (25 * 150 * 0.061)]]) * qdd
    np.testing.assert_allclose(ctl.ModifiedTaughtData().continuous(q, qd, qdd), expected, rtol=1e-12)


def test_gnn_controller_refuses_inputs_beyond_z_max():
    net = initial_network(NominalModel(), np.full((2, 5), 0.05))
    with pytest.raises(ctl.ControllerError, match=r"leaves the network's input range: q of joint 1 reaches"):
        ctl.GnnController(net).command(CIRCLE)


def test_bad_hold_rule_and_dt():
    with pytest.raises(ctl.ControllerError, match="hold must be one of"):
        ctl.TaughtData().command(CIRCLE, hold="late")
    with pytest.raises(ctl.ControllerError, match="dt = 0"):
        ctl.TaughtData().command(CIRCLE, dt=0)
