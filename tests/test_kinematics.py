"""Kinematics (eqs. 7, 11) against independent oracles: IK(FK(q)) = q, finite differences
of FK for the Jacobian and its derivative, and hand-derived reach limits."""

import math

import numpy as np
import pytest

from pycontrol.model.kinematics import ArmKinematics, KinematicsError

ARM = ArmKinematics()


def test_forward_kinematics_is_eq_7_by_hand():
    # q1 = 0, q2 = pi/2: link 1 along +y (0.25 m), link 2 along +x (0.215 m)
    np.testing.assert_allclose(ARM.forward([0.0, math.pi / 2]), [0.215, 0.25], atol=1e-15)
    np.testing.assert_allclose(ARM.forward([math.pi / 2, 0.3]),
                               [0.25 + 0.215 * math.cos(0.3), -0.215 * math.sin(0.3)], atol=1e-15)


def test_inverse_inverts_forward_on_the_branch():
    rng = np.random.default_rng(7)
    q = np.column_stack([rng.uniform(-3.0, 3.0, 500), rng.uniform(0.06, math.pi - 0.06, 500)])
    back = ARM.inverse(ARM.forward(q))
    np.testing.assert_allclose(back[:, 1], q[:, 1], atol=1e-11)
    np.testing.assert_allclose(np.angle(np.exp(1j * (back[:, 0] - q[:, 0]))), 0.0, atol=1e-11)  # q1 mod 2 pi


def test_forward_inverts_inverse_on_the_corner_points():
    p = np.array([[0.35, 0.00], [0.41, 0.05], [0.28, 0.20], [0.35, 0.28]])
    np.testing.assert_allclose(ARM.forward(ARM.inverse(p)), p, atol=1e-15)
    assert np.all(ARM.inverse(p)[:, 1] > 0)  # the 0 < q2 < pi branch


def test_jacobian_and_its_derivative_match_finite_differences():
    rng = np.random.default_rng(3)
    q = rng.uniform([-2, 0.2], [2, 2.9], (20, 2))
    qd = rng.uniform(-1, 1, (20, 2))
    h = 1e-6
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        fd = (ARM.forward(q + e) - ARM.forward(q - e)) / (2 * h)
        np.testing.assert_allclose(ARM.jacobian(q)[:, :, j], fd, atol=1e-9)
    fd_dot = (ARM.jacobian(q + h * qd) - ARM.jacobian(q - h * qd)) / (2 * h)
    np.testing.assert_allclose(ARM.jacobian_dot(q, qd), fd_dot, atol=1e-9)


def test_joint_derivatives_along_a_curve_match_finite_differences_of_ik():
    def curve(s):  # any smooth curve in the workspace, parameter s
        return np.column_stack([0.3 + 0.05 * np.cos(3 * s), 0.1 + 0.04 * np.sin(2 * s)])

    s = np.linspace(0, 2, 15)
    h = 1e-5
    dp = (curve(s + h) - curve(s - h)) / (2 * h)
    ddp = (curve(s + h) - 2 * curve(s) + curve(s - h)) / h ** 2
    q, dq, ddq = ARM.joint_derivatives(curve(s), dp, ddp)
    q_of = lambda s: ARM.inverse(curve(s))  # noqa: E731
    np.testing.assert_allclose(dq, (q_of(s + h) - q_of(s - h)) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(ddq, (q_of(s + h) - 2 * q_of(s) + q_of(s - h)) / h ** 2, atol=2e-4)


def test_the_fig_7_point_as_printed_is_out_of_reach_and_named():
    expected = r"\(0\.35, 0\.38\) m is 0\.5166 m from the base, beyond l1 \+ l2"
    with pytest.raises(KinematicsError, match=expected):
        ARM.inverse([[0.35, 0.10], [0.41, 0.15], [0.28, 0.30], [0.35, 0.38]])


def test_points_near_the_singularities_are_named():
    r_min, r_max = ARM.reach
    assert r_max == pytest.approx(math.sqrt(0.25 ** 2 + 0.215 ** 2 + 2 * 0.25 * 0.215 * math.cos(0.05)))
    with pytest.raises(KinematicsError, match="stretched-arm singularity q2 = 0"):
        ARM.check_reachable([0.0, 0.4649])
    with pytest.raises(KinematicsError, match=r"inside \|l1 - l2\| = 0\.035"):
        ARM.check_reachable([0.02, 0.0])
    with pytest.raises(KinematicsError, match="folded-arm singularity"):
        ARM.check_reachable([0.036, 0.0])
    ArmKinematics(min_elbow_angle=0.0).check_reachable([0.0, 0.4649])  # no margin asked for


@pytest.mark.parametrize("kwargs, message", [({"l1": -0.1}, "l1 = -0.1"), ({"l2": float("nan")}, "l2 = nan"),
                                             ({"min_elbow_angle": 2.0}, "min_elbow_angle = 2.0")])
def test_bad_arms_are_refused(kwargs, message):
    with pytest.raises(KinematicsError, match=message):
        ArmKinematics(**kwargs)


def test_bad_shapes_are_named():
    with pytest.raises(KinematicsError, match=r"points must have shape \(N, 2\)"):
        ARM.inverse(np.zeros((3, 3)))
