"""The Modelica source: the explicit ODE pymoca + pycontrol.plant.modelica make of it, against an
independent NumPy implementation of eqs. 3-7 (tests/arm_oracle.py); and the closed models
of ContourArm.Tests simulated by a second Modelica compiler (rumoca), against analytic
solutions, the NumPy oracle and the plant FMU."""

from dataclasses import dataclass

import numpy as np
import pytest

import arm_oracle
from pycontrol.errors import ModelError
from pycontrol.plant.modelica import load_model
from pycontrol.resources import modelica_dir

MODELICA_DIR = modelica_dir()


@pytest.fixture(scope="module")
def model():
    return load_model()


def test_boundary_matches_the_fmu_contract(model):
    assert [v.name for v in model.inputs] == ["u1", "u2"]
    assert [v.name for v in model.outputs] == ["q1", "q2", "qd1", "qd2", "qdd1", "qdd2",
                                               "tau1", "tau2", "x", "y"]
    names = {v.name for v in model.parameters}
    contract = set("Kp1 Kp2 Kv1 Kv2 Kt1 Kt2 k1 k2 JM1 JM2 m1 m2 l1 l2 lg1 lg2 D1 D2 mu1 mu2 "
                   "tau_max1 tau_max2 v_fric q1_0 q2_0 qd1_0 qd2_0".split())
    assert contract <= names
    for v in (*model.parameters, *model.inputs, *model.outputs):
        assert v.description and v.description != v.name, v.name
    units = {v.name: v.unit for v in (*model.parameters, *model.inputs, *model.outputs)}
    assert units["u1"] == "rad" and units["qd2"] == "rad/s" and units["qdd1"] == "rad/s2"
    assert units["tau1"] == "N.m" and units["x"] == "m" and units["Kt1"] == "N.m.s2/rad"
    assert units["m1"] == "kg" and units["JM2"] == "kg.m2" and units["D1"] == "N.m.s/rad"


def test_defaults_are_the_papers(model):
    d = model.parameter_defaults
    for key, value in arm_oracle.PAPER.items():
        assert d[key] == pytest.approx(value), key


@pytest.mark.parametrize("overrides", [{}, {"D1": 8.0, "D2": 8.0, "mu1": 0.32, "mu2": 0.32},
                                       {"m1": 3.5, "m2": 1.5, "mu_s1": 0.2, "mu_s2": 0.1}])
def test_ode_matches_numpy_oracle_at_random_points(model, overrides):
    rng = np.random.default_rng(1)
    p = arm_oracle.params(**overrides)
    pv = model.parameter_vector(overrides)
    for _ in range(50):
        q = rng.uniform(-2, 2, 2)
        qd = rng.uniform(-1, 1, 2) * rng.choice([1e-4, 1e-2, 1])
        u = q + rng.uniform(-1, 1, 2) * rng.choice([1e-4, 1e-2])  # in and out of saturation
        xdot = np.asarray(model.ode(np.r_[q, qd], u, pv)).ravel()
        np.testing.assert_allclose(xdot[:2], qd, rtol=0, atol=0)
        np.testing.assert_allclose(xdot[2:], arm_oracle.accelerations(p, q, qd, u), rtol=1e-12, atol=1e-12)
        y = np.asarray(model.out(np.r_[q, qd], u, pv)).ravel()
        np.testing.assert_allclose(y[6:8], arm_oracle.torque(p, q, qd, u), rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(y[8:10], arm_oracle.tool_point(p, q), rtol=1e-14)


def test_initial_states_come_from_parameters(model):
    pv = model.parameter_vector({"q1_0": 0.3, "q2_0": -1.2, "qd1_0": 0.01, "qd2_0": -0.02})
    np.testing.assert_allclose(np.asarray(model.init(pv)).ravel(), [0.3, -1.2, 0.01, -0.02])


def test_unknown_parameter_is_refused(model):
    with pytest.raises(ModelError, match="unknown parameter 'mass1'"):
        model.parameter_vector({"mass1": 1.0})


def test_missing_model_is_a_clear_error(tmp_path):
    with pytest.raises(ModelError, match="no Modelica files"):
        load_model(str(tmp_path), "ContourArm.ServoArm")


# ---- the closed models of ContourArm.Tests, simulated by a second compiler (rumoca) ----------
#
# rumoca (PyPI) parses, flattens and simulates the Modelica source on its own; pymoca plays no
# part in it. Its "rk-like" solver at rtol 1e-10 agrees with CasADi IDAS at rtol 1e-12 within
# ~1e-11 rad on the step models (measured), so the tolerances below are set by what is
# compared against it (analytic solutions, NumPy models, the FMU), each stated where used.

TESTS_DIR = MODELICA_DIR / "ContourArm" / "Tests"
RUMOCA_CONFIG = dict(solver="rk-like", rtol=1e-10, atol=1e-12)


def _test_models() -> list[str]:
    return (TESTS_DIR / "package.order").read_text().split()


@pytest.fixture(scope="module")
def rumoca_session():
    import rumoca

    return rumoca.Session(roots=[str(MODELICA_DIR)])


@dataclass
class RumocaRun:
    """One rumoca simulation over the model's experiment, sampled on its output grid.

    ``t`` (N,) [s] is the experiment's grid; ``values(name)`` (N,) the variable there.
    At an event instant rumoca emits two rows; the later (post-event) row is used.
    """

    time: np.ndarray
    result: object
    t: np.ndarray

    def values(self, name: str) -> np.ndarray:
        idx = np.searchsorted(self.time, self.t + 1e-12, side="right") - 1
        assert np.abs(self.time[idx] - self.t).max() < 1e-12, "rumoca's output misses grid points"
        return np.asarray(self.result[name])[idx]


def _experiment_of(name: str):
    from pycontrol.plant.modelica import _class, _experiment, _parse_tree

    return _experiment(_class(_parse_tree(MODELICA_DIR), f"ContourArm.Tests.{name}"))


def _simulate_rumoca(session, name: str) -> RumocaRun:
    import rumoca

    exp = _experiment_of(name)
    model = session.load(str(TESTS_DIR / f"{name}.mo"), model=f"ContourArm.Tests.{name}")
    result = model.simulate(t=(exp.start_time, exp.stop_time), dt=exp.interval,
                            config=rumoca.SimConfig(**RUMOCA_CONFIG))
    n = round((exp.stop_time - exp.start_time) / exp.interval)
    return RumocaRun(np.asarray(result.time), result, exp.start_time + exp.interval * np.arange(n + 1))


def test_tests_package_is_complete_and_closed():
    """package.order lists exactly the files; every file has `within`; every model an experiment."""
    files = sorted(p.stem for p in TESTS_DIR.glob("*.mo") if p.stem != "package")
    assert sorted(_test_models()) == files
    for path in TESTS_DIR.glob("*.mo"):
        assert path.read_text().startswith("within ContourArm"), path.name
    for name in files:
        exp = _experiment_of(name)
        assert exp.stop_time > exp.start_time and 0 < exp.tolerance < 1e-6 and exp.interval > 0, name
    import rumoca

    for name in files:
        assert not [d for d in rumoca.validate(str(TESTS_DIR / f"{name}.mo")) if d.level == "error"], name


@pytest.mark.parametrize("name", _test_models())
def test_rumoca_simulates_every_test_model(rumoca_session, name):
    run = _simulate_rumoca(rumoca_session, name)
    assert run.time[-1] == pytest.approx(_experiment_of(name).stop_time)
    for var in run.result.names:
        assert np.all(np.isfinite(np.asarray(run.result[var]))), var


def test_servo_axis_saturates_then_settles(rumoca_session):
    """ServoAxisSaturation: while saturated, tau is exactly tau_max and the inertia accelerates
    uniformly (analytic); the whole response matches a NumPy model of the same equations."""
    from scipy.integrate import solve_ivp

    run = _simulate_rumoca(rumoca_session, "ServoAxisSaturation")
    J, u_step, t_step, Kp, Kv, Kt, tau_max = 0.3, 0.5, 0.1, 25.0, 150.0, 0.104, 2.0
    t, phi, tau = run.t, run.values("phi"), run.values("axis.tau")
    assert np.all(np.abs(tau) <= tau_max)  # never above the limit, not even by rounding
    saturated = (t >= t_step) & (t < t_step + 0.25)  # the first 0.3 s of the step: analytic
    assert np.all(tau[saturated] == tau_max)
    np.testing.assert_allclose(phi[saturated], 0.5 * tau_max / J * (t[saturated] - t_step) ** 2,
                               rtol=0, atol=1e-10)

    def rhs(_t, s, u):
        demand = Kt * Kv * (Kp * (u - s[0]) - s[1])
        return [s[1], np.clip(demand, -tau_max, tau_max) / J]

    before = t <= t_step
    after = solve_ivp(rhs, (t_step, t[-1]), [0.0, 0.0], args=(u_step,), method="DOP853", rtol=1e-12,
                      atol=1e-14, t_eval=t[~before])
    np.testing.assert_allclose(phi[before], 0.0, atol=0)
    np.testing.assert_allclose(phi[~before], after.y[0], rtol=0, atol=1e-8)
    assert tau[-1] == pytest.approx(0.0, abs=1e-3) and phi[-1] == pytest.approx(u_step, abs=1e-4)


def test_friction_coast_down_is_exponential_minus_coulomb(rumoca_session):
    """FrictionCoastDown: J dw/dt = -(D w + mu tanh(w/v_reg)); for w >> v_reg, tanh = 1 and
    w(t) = (w0 + mu/D) exp(-D t / J) - mu/D (tanh(20) = 1 - 8e-18)."""
    run = _simulate_rumoca(rumoca_session, "FrictionCoastDown")
    J, w0, D, mu, v_reg = 0.01, 1.0, 0.05, 0.02, 1e-3
    w = run.values("w")
    analytic = (w0 + mu / D) * np.exp(-D * run.t / J) - mu / D
    fast = w > 20 * v_reg
    assert fast.sum() > 200
    np.testing.assert_allclose(w[fast], analytic[fast], rtol=0, atol=1e-9)
    t_stop = J / D * np.log((w0 + mu / D) / (mu / D))  # where the analytic w reaches 0
    late = run.t > t_stop + 0.01
    assert late.any() and np.all(np.abs(w[late]) < v_reg)


def test_friction_curve_matches_its_formula(rumoca_session):
    """FrictionCurve: tau_f over a velocity sweep equals D v + (mu + mu_s exp(-(v/v_st)^2)) tanh(v/v_reg)."""
    run = _simulate_rumoca(rumoca_session, "FrictionCurve")
    D, mu, mu_s, v_st, v_reg, v_max = 8.0, 0.32, 0.1, 0.01, 1e-3, 0.05
    v = v_max * (2 * run.t - 1)
    np.testing.assert_allclose(run.values("friction.qd"), v, rtol=0, atol=1e-15)
    expected = D * v + (mu + mu_s * np.exp(-(v / v_st) ** 2)) * np.tanh(v / v_reg)
    np.testing.assert_allclose(run.values("friction.tau_f"), expected, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(run.values("phi"), v_max * (run.t ** 2 - run.t), rtol=0, atol=1e-10)
    # the Stribeck peak sits near |v| = 2 v_reg and exceeds mu by almost mu_s
    assert expected.max() > mu + 0.9 * mu_s


def test_two_link_mechanics_conserve_energy(rumoca_session):
    """TwoLinkFreeMotion: no torque, no friction: 1/2 qd' M(q) qd (M from the tests' own NumPy
    oracle, eqs. 3, 5) is constant while the links swing through a range of q2."""
    run = _simulate_rumoca(rumoca_session, "TwoLinkFreeMotion")
    p = arm_oracle.params()
    q = np.column_stack([run.values("arm.q1"), run.values("arm.q2")])
    qd = np.column_stack([run.values("arm.qd1"), run.values("arm.qd2")])
    energy = np.array([0.5 * qd[k] @ arm_oracle.mass_matrix(p, q[k]) @ qd[k] for k in range(len(q))])
    assert np.ptp(q[:, 1]) > 1.0  # the coupling terms are exercised
    assert np.abs(energy / energy[0] - 1).max() < 1e-9


def _step_commands(t, t_step, amplitude):
    return np.where(t[:, None] < t_step, 0.0, np.asarray(amplitude, dtype=float)[None, :])


#: rumoca vs the FMU on commands that are piecewise constant on the FMU's 1 ms hold grid, so
#: both simulate exactly the same problem. The bound is the FMU's own accuracy at its default
#: tolerance 1e-11 (measured against rumoca: <= 1.7e-9 rad for ME, whose CVODE restarts at
#: every hold, 1.7e-10 for CS) with margin; rumoca itself is ~1e-11 off the IDAS reference.
#: Torques: the servo gain Kt Kv Kp = 390 N.m/rad times that (measured <= 4.3e-7 N.m).
Q_AGREEMENT = 1e-8
TAU_AGREEMENT = 5e-6


@pytest.mark.parametrize("name, amplitude, saturates", [("ServoArmStep", (0.003, -0.002), False),
                                                      ("ServoArmSaturatingStep", (0.2, -0.2), True)])
def test_rumoca_matches_the_fmu_on_step_commands(rumoca_session, fmu, name, amplitude, saturates):
    from pycontrol.plant import simulate

    run = _simulate_rumoca(rumoca_session, name)
    u = _step_commands(run.t, 0.1, amplitude)
    np.testing.assert_array_equal(np.column_stack([run.values("arm.u1"), run.values("arm.u2")]), u)
    q_rumoca = np.column_stack([run.values("arm.q1"), run.values("arm.q2")])
    tau_rumoca = np.column_stack([run.values("arm.tau1"), run.values("arm.tau2")])
    tau_max = np.array([2.0, 1.0])
    for interface in ("CoSimulation", "ModelExchange"):
        r = simulate(u, t=run.t, interface=interface, fmu=fmu)
        print(f"rumoca vs FMU {interface} [{name}]: max|dq| = {np.abs(r.q - q_rumoca).max():.2e} rad, "
              f"max|dtau| = {np.abs(r.tau - tau_rumoca).max():.2e} N.m")
        assert np.abs(r.q - q_rumoca).max() <= Q_AGREEMENT, interface
        assert np.abs(r.tau - tau_rumoca).max() <= TAU_AGREEMENT, interface
    assert np.all(np.abs(tau_rumoca) <= tau_max)
    reached = np.isclose(np.abs(tau_rumoca), tau_max, rtol=0, atol=0).any(axis=0)
    assert list(reached) == [saturates, saturates]


def test_rumoca_continuous_sine_matches_the_fmu_under_fine_midpoint_holds(rumoca_session, fmu):
    """ServoArmSine drives the arm with continuous sines; the FMU only knows held commands.
    Holding u(t_k + dt/2) over [t_k, t_k + dt) differs from the continuous signal by a
    zero-mean sawtooth, whose effect on q is O(dt^2): halving dt must quarter the difference
    (if the two compilers disagreed, an O(1) rest would remain), and the Richardson
    extrapolation (4 q(dt/2) - q(dt)) / 3 must agree with rumoca far below either."""
    from pycontrol.plant import simulate

    run = _simulate_rumoca(rumoca_session, "ServoArmSine")
    q_rumoca = np.column_stack([run.values("arm.q1"), run.values("arm.q2")])

    def command(t):
        return np.column_stack([0.10 * np.sin(2 * np.pi * 0.5 * t), 0.08 * np.sin(2 * np.pi * 0.7 * t + 0.3)])

    np.testing.assert_allclose(np.column_stack([run.values("arm.u1"), run.values("arm.u2")]),
                               command(run.t), rtol=0, atol=1e-15)
    params = {"D1": 8.0, "D2": 8.0, "mu1": 0.32, "mu2": 0.32}
    q_held, errors = {}, {}
    for sub in (4, 8):  # holds of 0.25 ms and 0.125 ms
        dt = run.t[1] / sub
        t = np.arange(run.t.size * sub - sub + 1) * dt
        q_held[sub] = simulate(command(t + dt / 2), t=t, params=params, interface="CoSimulation",
                               fmu=fmu).q[::sub]
        errors[sub] = np.abs(q_held[sub] - q_rumoca).max()
    extrapolated = (4 * q_held[8] - q_held[4]) / 3
    print(f"rumoca sine vs FMU CS midpoint holds: 0.25 ms {errors[4]:.2e}, 0.125 ms {errors[8]:.2e}, "
          f"Richardson {np.abs(extrapolated - q_rumoca).max():.2e} rad")
    assert 3.5 < errors[4] / errors[8] < 4.5, errors
    assert errors[8] < 2e-7, errors
    assert np.abs(extrapolated - q_rumoca).max() < 2e-8


def _simulate_pymoca(name: str, t: np.ndarray, breaks=(0.1,)) -> dict[str, np.ndarray]:
    """The closed model through this project's own compiler path (pymoca ->
    pycontrol.plant.modelica), integrated by CasADi IDAS (rtol 1e-10) with time as an extra state,
    restarted at the step instants ``breaks`` (t = 0.1 s in every step model). Returns state
    name -> (N,) values on ``t``."""
    import casadi as ca

    model = load_model(str(MODELICA_DIR), f"ContourArm.Tests.{name}")
    p = model.parameter_vector()
    x = ca.SX.sym("x", len(model.states))
    clock = ca.SX.sym("time")
    u = clock if [v.name for v in model.inputs] == ["time"] else ca.SX(0, 1)
    assert model.ode.size1_in(1) == u.numel(), [v.name for v in model.inputs]
    dae = {"x": ca.vertcat(x, clock), "ode": ca.vertcat(model.ode(x, u, p), 1)}
    state = np.r_[np.asarray(model.init(p)).ravel(), t[0]]
    rows = [state[:-1]]
    edges = [0] + [int(np.searchsorted(t, b)) for b in breaks if t[0] < b < t[-1]] + [t.size - 1]
    for a, b in zip(edges[:-1], edges[1:]):
        integ = ca.integrator("segment", "idas", dae, float(t[a]), list(t[a + 1:b + 1]),
                              {"reltol": 1e-10, "abstol": 1e-12, "max_num_steps": 100000})
        xf = np.asarray(integ(x0=state)["xf"])
        rows += list(xf[:-1].T)
        state = xf[:, -1]
    values = np.array(rows)
    return {v.name: values[:, i] for i, v in enumerate(model.states)}


@pytest.mark.parametrize("name", _test_models())
def test_pymoca_and_rumoca_flatten_the_same_equations(rumoca_session, name):
    """The two Modelica compilers, each with its own flattening, on the same closed model with
    its inline (here continuous) inputs: every state [rad, rad/s] agrees within 5e-8. No FMU
    and no hold are involved. The bound is set by IDAS, which has no event handling: at the
    bang-bang torque switches of the saturating models it loses accuracy (at rtol 1e-12 it
    fails there outright); measured 1.3e-8 on ServoAxisSaturation, <= 4e-9 elsewhere."""
    run = _simulate_rumoca(rumoca_session, name)
    ours = _simulate_pymoca(name, run.t)
    assert ours
    worst = max(np.abs(values - run.values(state)).max() for state, values in ours.items())
    print(f"pymoca vs rumoca [{name}]: max |state difference| = {worst:.2e}")
    assert worst < 5e-8
