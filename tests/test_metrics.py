"""Metrics against hand-computed cases (issue 4)."""

import numpy as np
import pytest

from pycontrol.control.metrics import MetricsError, contour_errors, e_rms, torque_use, tracking_metrics
from pycontrol.motion.paths import Circle


def test_e_rms_is_the_papers_formula():
    """sqrt(sum_j [(q1d - q1)^2 + (q2d - q2)^2]) / sqrt(2N), by hand for N = 2."""
    objective = np.zeros((2, 2))
    actual = np.array([[3.0, 4.0], [0.0, 0.0]])
    assert e_rms(objective, actual) == pytest.approx(np.sqrt(25.0) / np.sqrt(4.0))


def test_contour_error_is_the_distance_to_the_path():
    circle = Circle((0.28, 0.12), 0.02)
    angles = np.linspace(0, 2 * np.pi, 9)
    off = np.array([1e-6, -2e-6, 0, 3e-6, 1e-9, 0, 0, 5e-6, 1e-6])
    radial = np.column_stack([np.cos(angles), np.sin(angles)])
    points = np.array([0.28, 0.12]) + (0.02 + off)[:, None] * radial
    np.testing.assert_allclose(contour_errors(circle, points), np.abs(off), atol=1e-15)


def test_tracking_metrics_in_mm_and_torque_use():
    circle = Circle((0.28, 0.12), 0.02)
    p = np.array([[0.30, 0.12], [0.28, 0.14]])
    m = tracking_metrics(q_objective=np.zeros((2, 2)), q_actual=np.full((2, 2), 1e-6), p_objective=p,
                         p_actual=p + [1e-6, 0.0], tau=np.array([[1.0, -0.5], [-1.5, 0.2]]),
                         tau_max=(2.0, 1.0), path=circle)
    assert m.e_rms_joint_rad == pytest.approx(1e-6)
    assert m.e_rms_cart_mm == pytest.approx(1e-3 / np.sqrt(2))
    assert m.contour_err_max_mm == pytest.approx(1e-3, rel=1e-6)
    assert m.torque_use == pytest.approx((0.75, 0.5))
    np.testing.assert_allclose(torque_use([[0.0, 1.0]], [1.0, 1.0]), [0.0, 1.0])


def test_bad_inputs_are_named():
    with pytest.raises(MetricsError,
                       match=r"actual has non-finite values, first at \(sample, column\) \[1, 0\]"):
        e_rms(np.zeros((2, 2)), np.array([[0, 0], [np.nan, 0]]))
    with pytest.raises(MetricsError, match="objective must be"):
        e_rms(np.zeros(3), np.zeros(3))
    with pytest.raises(MetricsError, match="differ in shape"):
        e_rms(np.zeros((2, 2)), np.zeros((3, 2)))
    with pytest.raises(MetricsError, match="tau_max must be two finite numbers > 0"):
        torque_use(np.zeros((2, 2)), [1.0, 0.0])
