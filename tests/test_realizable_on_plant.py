"""Realizable trajectories on the plant FMU (issue 3's corner case): the raw objective
trajectory saturates the motors and loses the contour; the paper and optimal ones, fed
through the nominal inverse-dynamics feedforward held over 1 ms, never reach the FMU's
torque limits (its own tau output, at every hold instant and inside the holds) and keep
the contour within eps_max + 0.01 mm."""

import numpy as np
import pytest

from pycontrol.paths import Polyline, RoundedPolyline
from pycontrol.phase_plane import Limits
from pycontrol.trajectory import constant_speed, optimal, paper, run_on_plant

CORNERS = [(0.35, 0.00), (0.41, 0.05), (0.28, 0.20), (0.35, 0.28)]
OBJECTIVE = Polyline(CORNERS)
DT = 1e-3  # command (hold) period [s]

VARIANTS = {"eps-2mm": (2e-3, (2.0, 1.0)), "eps-0.5mm": (5e-4, (2.0, 1.0)), "eps-2mm-tight": (2e-3, (1.0, 0.5))}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_raw_trajectory_saturates_and_loses_the_contour(fmu, variant):
    eps, tau_max = VARIANTS[variant]
    run = run_on_plant(constant_speed(OBJECTIVE, speed=0.2), dt=DT, tau_max=tau_max, fmu=fmu)
    assert run.saturated
    assert np.max(run.contour_error) > eps + 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("law", [paper, optimal])
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_realizable_trajectories_stay_within_torque_and_contour(fmu, variant, law):
    eps, tau_max = VARIANTS[variant]
    limits = Limits(tau_max=tau_max, speed=0.2, command_period=DT)
    traj = law(RoundedPolyline(CORNERS, eps_max=eps), limits)
    run = run_on_plant(traj, dt=DT, tau_max=tau_max, objective=OBJECTIVE, fmu=fmu)
    assert not run.saturated and np.all(run.torque_ratio < 1)
    assert np.max(run.torque_ratio) > 0.99  # and the limits are used
    assert np.max(run.contour_error) <= eps + 1e-5
    assert np.max(run.tracking_error) <= 1e-5


def test_a_plan_at_the_exact_limits_saturates_a_held_command(fmu):
    """Why the 1 ms-hold servo needs its ripple planned for: the minimum-time plan without
    it uses tau_max exactly, and the held command's torque ripple then reaches the limit."""
    traj = optimal(RoundedPolyline(CORNERS, eps_max=2e-3), Limits())
    assert run_on_plant(traj, dt=DT, fmu=fmu).saturated
