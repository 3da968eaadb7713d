"""Controllers behind one interface and their hold treatment (issue 4)."""

import numpy as np
import pytest

from pycontrol.control import controllers as ctl
from pycontrol.control.drive import drive
from pycontrol.model.dynamics import NominalModel
from pycontrol.learning.network import initial_network
from pycontrol.control.metrics import run_metrics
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
    import arm_oracle

    p = arm_oracle.PAPER  # the paper's values, written out by hand
    m1 = (p["k1"] ** 2 * p["JM1"] + p["m1"] * p["lg1"] ** 2 + p["m2"] * (p["l1"] ** 2 + p["lg2"] ** 2)
          + p["m1"] * p["l1"] ** 2 / 3 + p["m2"] * p["l2"] ** 2 / 3)
    m2 = p["k2"] ** 2 * p["JM2"] + p["m2"] * p["lg2"] ** 2 + p["m2"] * p["l2"] ** 2 / 3
    q, qd, qdd = np.array([[0.3, 1.7]]), np.array([[0.05, -0.07]]), np.array([[0.02, 0.04]])
    expected = q + qd / 25.0 + np.array([[m1 / (25 * 150 * 0.104), m2 / (25 * 150 * 0.061)]]) * qdd
    np.testing.assert_allclose(ctl.ModifiedTaughtData().continuous(q, qd, qdd), expected, rtol=1e-12)


def test_gnn_controller_refuses_inputs_beyond_z_max():
    net = initial_network(NominalModel(), np.full((2, 5), 0.05))
    with pytest.raises(ctl.ControllerError, match=r"leaves the network's input range: the angle of joint 1 reaches"):
        ctl.GnnController(net).command(CIRCLE)


def test_bad_hold_rule_and_dt():
    with pytest.raises(ctl.ControllerError, match="hold must be one of"):
        ctl.TaughtData().command(CIRCLE, hold="late")
    with pytest.raises(ctl.ControllerError, match="dt = 0"):
        ctl.TaughtData().command(CIRCLE, dt=0)


def _oracle_inverse(p, q, qd, qdd, v_fric):
    """Eq. 12 from the independent NumPy arm (tests/arm_oracle.py): u = q + (Kv Kt qd +
    M(q) qdd + velocity terms + friction) / (Kp Kv Kt), and the interference and friction
    features; rows of (M, 2)."""
    import arm_oracle

    p = arm_oracle.params(**p, v_fric=v_fric)
    a = p["m2"] * p["l1"] * p["lg2"]
    u, inter, fric = (np.empty_like(q) for _ in range(3))
    for k in range(q.shape[0]):
        m = arm_oracle.mass_matrix(p, q[k])
        own = arm_oracle.mass_matrix(p, np.array([q[k, 0], np.pi / 2]))  # cos q2 = 0: the own inertias
        s2 = np.sin(q[k, 1])
        velocity = np.array([-2 * a * qd[k, 0] * qd[k, 1] * s2 - a * qd[k, 1] ** 2 * s2, a * qd[k, 0] ** 2 * s2])
        fric[k] = arm_oracle.friction(p, qd[k])
        inter[k] = m @ qdd[k] - np.diag(own) * qdd[k] + velocity
        kp = np.array([p["Kp1"], p["Kp2"]])
        kvkt = np.array([p["Kv1"] * p["Kt1"], p["Kv2"] * p["Kt2"]])
        u[k] = q[k] + (kvkt * qd[k] + m @ qdd[k] + velocity + fric[k]) / (kp * kvkt)
    return u, inter, fric


def _oracle_network(network, z):
    """Eq. 16 written out unit by unit, z (M, 2, n)."""
    out = np.zeros(z.shape[:2])
    for j, joint in enumerate(network.joints):
        r = (z[:, j, None, :] - joint.mu[None]) / joint.sigma[None]  # (M, U, n)
        out[:, j] = np.exp(-0.5 * np.einsum("mut,utk,muk->mu", r, joint.h, r)) @ joint.w
    return out


def _perturbed_network(friction: bool):
    """An appendix network with every parameter moved (full h), so nothing is at its
    initial value by accident."""
    from pycontrol.learning.network import JointNetwork

    model = NominalModel(SMALL_FRICTION, sign_smoothing=1e-3)
    net = initial_network(model, np.tile([3.0, 1.0, 2.0, 1.0, 0.05][:5 if friction else 4], (2, 1)), friction=friction)
    rng = np.random.default_rng(5)
    joints = []
    for j in net.joints:
        a = 0.1 * rng.normal(size=j.h.shape)
        joints.append(JointNetwork(mu=j.mu + 0.05 * rng.normal(size=j.mu.shape), sigma=j.sigma * rng.uniform(0.8, 1.2, j.sigma.shape),
                                   h=j.h + a @ np.swapaxes(a, 1, 2), w=j.w * rng.uniform(0.5, 1.5, j.w.shape)))
    return net.with_joints(joints)


@pytest.mark.parametrize("name", ["taught", "mtd", "nominal", "gnn_nfc", "gnn_fc", "gnn_residual"])
def test_symbolic_form_is_the_controller_against_independent_definitions(name):
    """Every registry controller's CasADi form (what the controller FMU compiles), evaluated
    through continuous(), against the arm oracle's eq. 12 and eq. 16 written out, at random
    desired motions; the function is (q, qd, qdd) -> u with (2,) each."""
    from pycontrol.experiment.registry import kind

    entry = kind(name)
    model = NominalModel(SMALL_FRICTION, sign_smoothing=1e-3)
    network = _perturbed_network(friction=entry.network.friction) if entry.learned else None
    controller = entry.build(model, network)
    f = controller.symbolic()
    assert [f.size_in(i) for i in range(3)] == [(2, 1)] * 3 and f.size_out(0) == (2, 1)
    rng = np.random.default_rng(11)
    q = rng.uniform([-0.5, 0.3], [1.0, 2.5], (40, 2))
    qd, qdd = rng.normal(scale=0.2, size=(40, 2)), rng.normal(scale=0.5, size=(40, 2))
    qd[:5] = rng.normal(scale=1e-3, size=(5, 2))  # inside the Coulomb smoothing
    u_nominal, inter, fric = _oracle_inverse(SMALL_FRICTION, q, qd, qdd, v_fric=1e-3)
    if name == "taught":
        expected = q
    elif name == "mtd":
        expected = q + qd / 25.0 + qdd * (np.diag(_own_inertia()) / (25 * 150 * np.array([0.104, 0.061])))
    elif name == "nominal":
        expected = u_nominal
    else:
        z = np.stack([q, qd, qdd, inter] + ([fric] if network.friction else []), axis=2)
        expected = _oracle_network(network, z) + (u_nominal if name == "gnn_residual" else 0)
    got = controller.continuous(q, qd, qdd)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(got[3], np.asarray(f(q[3], qd[3], qdd[3])).ravel())  # one row, the same


def _own_inertia():
    import arm_oracle

    return arm_oracle.mass_matrix(arm_oracle.PAPER, np.array([0.0, np.pi / 2]))


def test_a_controller_is_its_parametric_form_only():
    """A new controller implements parametric() alone: continuous(), symbolic(), command()
    and the hold rules come with it; a malformed form is refused by name."""
    import casadi as ca

    class Scaled(ctl.Controller):
        label = "scaled"

        def parametric(self):
            q, qd, qdd, k = ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("qdd", 2), ca.SX.sym("k", 1)
            return ca.Function("scaled", [q, qd, qdd, k], [k * q + 0 * qd * qdd]), np.array([2.0])

    np.testing.assert_allclose(Scaled().command(CIRCLE, hold="start").u, 2 * CIRCLE(CIRCLE.grid(1e-3)).q, rtol=1e-15)
    q = np.array([0.3, -0.2])
    np.testing.assert_allclose(np.asarray(Scaled().symbolic()(q, q, q)).ravel(), 2 * q, rtol=1e-15)

    class Malformed(ctl.Controller):
        label = "malformed"

        def parametric(self):
            q = ca.SX.sym("q", 3)
            return ca.Function("malformed", [q], [q]), np.zeros(0)

    with pytest.raises(ctl.ControllerError, match=r"malformed: parametric\(\) must give a function \(q, qd, qdd, theta\)"):
        Malformed().continuous(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)))
    with pytest.raises(TypeError, match="parametric"):
        type("NoForm", (ctl.Controller,), {})()


def test_hold_quadrature_nodes_and_weights():
    """The average rule's nodes lie inside their hold and its weights add up to 1 per hold;
    applied to the command at the nodes they give command() exactly (the controller FMU
    sums the same products in the same order); midpoint and start rules are one node of
    weight 1 at t_k + dt/2 and t_k."""
    controller = ctl.NominalInverse(NominalModel(SMALL_FRICTION, sign_smoothing=1e-3))
    dt = 1e-3
    quadrature = controller.hold_quadrature(CIRCLE, dt=dt, hold="average")
    k = quadrature.hold
    assert quadrature.start[0] == 0 and quadrature.start[-1] == quadrature.time.size
    assert np.all(quadrature.time > quadrature.t[k]) and np.all(quadrature.time < quadrature.t[k] + dt)
    assert np.all(np.diff(quadrature.start) % 8 == 0)  # whole pieces of the 8-node rule
    sums = np.bincount(k, quadrature.weight)
    np.testing.assert_allclose(sums, 1.0, rtol=0, atol=1e-14)
    assert quadrature.time.size == 8 * quadrature.t.size  # smooth at 1 ms: one piece per hold, no slivers
    s = quadrature.sample
    np.testing.assert_array_equal(quadrature.values, controller.continuous(s.q, s.qd, s.qdd))
    np.testing.assert_array_equal(quadrature.apply().u, controller.command(CIRCLE, dt=dt).u)
    for hold, offset in (("midpoint", dt / 2), ("start", 0.0)):
        one = controller.hold_quadrature(CIRCLE, dt=dt, hold=hold)
        np.testing.assert_array_equal(one.time, one.t + offset)
        np.testing.assert_array_equal(one.weight, 1.0)
        np.testing.assert_array_equal(one.apply().u, controller.command(CIRCLE, dt=dt, hold=hold).u)
