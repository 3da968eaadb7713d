"""Trajectories against independent oracles: the paper's closed-form time laws (eqs. 19,
20) and their analytic derivatives, finite differences of IK of those points."""

import math

import numpy as np
import pytest

from pycontrol.model.kinematics import ArmKinematics, KinematicsError
from pycontrol.motion.paths import Circle, TrainingCurve
from pycontrol.motion.polylines import Polyline
from pycontrol.motion.trajectory import TrajectoryError, constant_speed, fixed_period

ARM = ArmKinematics()
CORNERS = [(0.35, 0.00), (0.41, 0.05), (0.28, 0.20), (0.35, 0.28)]


def _eq_20(t, centre=(0.3, 0.2), radius=0.02, period=10.0):
    w = 2 * math.pi / period
    c = np.asarray(centre)
    u = np.column_stack([np.cos(w * t), np.sin(w * t)])
    perp = np.column_stack([-u[:, 1], u[:, 0]])
    return c + radius * u, radius * w * perp, -radius * w ** 2 * u


def _eq_19(t, centre=(0.3, 0.2), radius=0.02, harmonic=3, ratio=0.2, period=10.0):
    w = 2 * math.pi / period
    return np.asarray(centre) + radius * (np.column_stack([np.cos(w * t), np.sin(w * t)])
                                          + ratio * np.column_stack([np.cos(harmonic * w * t),
                                                                     np.sin(harmonic * w * t)]))


def _fd_joint(points_of_t, t, h=1e-4):
    q = lambda t: ARM.inverse(points_of_t(t))  # noqa: E731
    return (q(t + h) - q(t - h)) / (2 * h), (q(t + h) - 2 * q(t) + q(t - h)) / h ** 2


def test_fixed_period_circle_is_eq_20_with_chain_rule_derivatives():
    traj = fixed_period(Circle((0.3, 0.2), 0.02), period=10.0)
    t = np.linspace(0, 10, 41)
    x = traj(t)
    p, v, a = _eq_20(t)
    np.testing.assert_allclose(x.p, p, atol=1e-15)
    np.testing.assert_allclose(x.v, v, atol=1e-15)
    np.testing.assert_allclose(x.a, a, atol=1e-15)
    np.testing.assert_allclose(x.q, ARM.inverse(p), atol=1e-14)
    qd, qdd = _fd_joint(lambda t: _eq_20(t)[0], t)
    np.testing.assert_allclose(x.qd, qd, atol=1e-9)
    np.testing.assert_allclose(x.qdd, qdd, atol=1e-6)
    assert traj.duration == 10.0


def test_fixed_period_training_curve_is_eq_19_with_chain_rule_derivatives():
    traj = fixed_period(TrainingCurve((0.3, 0.2), 0.02, harmonic=3), period=10.0)
    t = np.linspace(0, 10, 41)
    x = traj(t)
    np.testing.assert_allclose(x.p, _eq_19(t), atol=1e-14)
    h = 1e-4
    np.testing.assert_allclose(x.v, (_eq_19(t + h) - _eq_19(t - h)) / (2 * h), atol=1e-10)
    np.testing.assert_allclose(x.a, (_eq_19(t + h) - 2 * _eq_19(t) + _eq_19(t - h)) / h ** 2, atol=1e-7)
    qd, qdd = _fd_joint(_eq_19, t)
    np.testing.assert_allclose(x.qd, qd, atol=1e-8)
    np.testing.assert_allclose(x.qdd, qdd, atol=1e-5)


def test_fixed_period_starts_at_speed_and_gives_the_plant_start_state():
    traj = fixed_period(Circle((0.3, 0.2), 0.02), period=10.0)
    p, v, _ = _eq_20(np.array([0.0]))
    q0 = ARM.inverse(p[0])
    qd0 = np.linalg.solve(ARM.jacobian(q0), v[0])
    start = traj.initial_state
    np.testing.assert_allclose([start["q1_0"], start["q2_0"]], q0, atol=1e-15)
    np.testing.assert_allclose([start["qd1_0"], start["qd2_0"]], qd0, atol=1e-15)
    assert np.hypot(*qd0) > 0.01


def test_sample_is_a_uniform_grid_covering_the_motion(tmp_path):
    traj = fixed_period(Circle((0.3, 0.2), 0.02), period=10.0, duration=1.0005)
    x = traj.sample(1e-3)
    assert x.t[0] == 0.0 and x.t[-1] >= traj.duration and x.t[-2] < traj.duration
    np.testing.assert_allclose(np.diff(x.t), 1e-3, rtol=1e-9)
    assert x.q.shape == x.qd.shape == x.qdd.shape == x.p.shape == (x.t.size, 2)
    table = np.genfromtxt(x.to_csv(tmp_path / "traj.csv"), delimiter=",", names=True)
    np.testing.assert_allclose(table["qdd2rads2"], x.qdd[:, 1])
    np.testing.assert_allclose(table["ts"], x.t)
    low = traj(x.t, order=0)
    assert low.qd is None and low.qdd is None and low.v is None


def test_constant_speed_is_the_raw_trajectory():
    raw = constant_speed(Polyline(CORNERS), speed=0.2)
    length = sum(math.dist(a, b) for a, b in zip(CORNERS[:-1], CORNERS[1:]))
    assert raw.duration == pytest.approx(length / 0.2)
    t = np.linspace(0, raw.duration, 200)
    np.testing.assert_allclose(np.hypot(*raw(t).v.T), 0.2, rtol=1e-14)
    after = raw(np.array([raw.duration + 0.5, -0.1]))
    np.testing.assert_allclose(after.p, [CORNERS[-1], CORNERS[0]], atol=1e-15)
    np.testing.assert_allclose(after.qd, 0.0)


def test_unreachable_path_is_refused_naming_the_point():
    printed = [(0.35, 0.10), (0.41, 0.15), (0.28, 0.30), (0.35, 0.38)]
    with pytest.raises(KinematicsError, match=r"path point \(0\.35, 0\.38\) m is 0\.5166 m from the base"):
        constant_speed(Polyline(printed), speed=0.2)
    with pytest.raises(KinematicsError, match="out of reach"):
        fixed_period(Circle((0.0, 0.45), 0.02), period=10.0)


@pytest.mark.parametrize("make, message", [
    (lambda: fixed_period(Circle((0.3, 0.2), 0.02), period=0.0), "period = 0.0: must be finite and > 0"),
    (lambda: fixed_period(Polyline(CORNERS), period=1.0), "needs a closed curve with a phase"),
    (lambda: constant_speed(Polyline(CORNERS), speed=-1), "speed = -1"),
    (lambda: fixed_period(Circle((0.3, 0.2), 0.02), period=1.0)([0.0], order=3), "order = 3"),
])
def test_bad_arguments_are_named(make, message):
    with pytest.raises(TrajectoryError, match=message):
        make()


def test_nominal_inverse_command_is_the_average_of_the_continuous_command_over_each_hold():
    """Against SciPy's adaptive quadrature of u(t) = eq. 12 over each hold, with the
    trajectory's torque jumps given as break points."""
    from scipy.integrate import quad

    from pycontrol.control.controllers import NominalInverse
    from pycontrol.model.dynamics import NominalModel
    from pycontrol.motion.polylines import RoundedPolyline
    from pycontrol.motion.trajectory import optimal

    traj = optimal(RoundedPolyline(CORNERS, eps_max=2e-3), ds=2e-3, angle=0.04)
    model = NominalModel(sign_smoothing=1e-3)
    dt = 1e-3
    command = NominalInverse(model).command(traj, dt=dt, hold="average")
    jumps = traj.law.switch_times
    with_jump = [int(k) for k in np.unique(np.floor(jumps[:5] / dt))]
    for k in [0, 1, 700, command.t.size - 2, *with_jump]:
        t0 = command.t[k]
        inside = [j for j in jumps if t0 < j < t0 + dt]
        for joint in range(2):
            def u(t):
                x = traj(np.array([t]))
                return model.inverse(x.q, x.qd, x.qdd)["u"][0, joint]
            mean = quad(u, t0, t0 + dt, points=inside or None, epsabs=1e-13, epsrel=1e-12, limit=200)[0] / dt
            assert command.u[k, joint] == pytest.approx(mean, abs=1e-11), (k, joint)



def test_kept_first_level_samples_change_no_command_and_are_neither_writable_nor_pickled():
    """The hold quadrature's first-level samples, kept on the trajectory for the next
    controller, give that controller the same bits as a trajectory that never kept any."""
    import pickle

    from pycontrol.control.controllers import NominalInverse
    from pycontrol.model.dynamics import NominalModel

    def circle():
        return fixed_period(Circle(centre=(0.28, 0.12), radius=0.02), period=1.0)

    model = NominalModel(sign_smoothing=1e-3)
    traj = circle()
    NominalInverse(model).command(traj, dt=1e-3, hold="average")  # keeps the samples
    assert traj._kept and all(not s.q.flags.writeable for s in traj._kept.values())
    other = NominalInverse(NominalModel(sign_smoothing=5e-3))  # another command: bisected elsewhere
    kept = other.command(traj, dt=1e-3, hold="average")
    fresh = other.command(circle(), dt=1e-3, hold="average")
    np.testing.assert_array_equal(kept.u, fresh.u)
    copy = pickle.loads(pickle.dumps(traj))
    assert copy._kept == {}
    t = np.linspace(0.0, 1.0, 11)
    np.testing.assert_array_equal(copy(t).qdd, traj(t).qdd)


def test_raw_trajectory_names_its_velocity_jumps():
    raw = constant_speed(Polyline(CORNERS), speed=0.2)
    corner_s = np.cumsum([math.dist(a, b) for a, b in zip(CORNERS[:-1], CORNERS[1:])])
    np.testing.assert_allclose(raw.law.switch_times, corner_s / 0.2, rtol=1e-14)
