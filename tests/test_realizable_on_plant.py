"""Realizable trajectories on the plant FMU (issue 3's corner case): the raw objective
trajectory saturates the motors and loses the contour; the paper and optimal ones, fed
through the nominal inverse-dynamics feedforward held over 1 ms, never reach the FMU's
torque limits (its own tau output, at every hold instant and inside the holds) and keep
the contour within eps_max + 0.01 mm."""

import numpy as np
import pytest

from pycontrol.control.controllers import NominalInverse
from pycontrol.control.drive import drive
from pycontrol.model.dynamics import NominalModel
from pycontrol.motion.polylines import Polyline, RoundedPolyline
from pycontrol.motion.phase_plane import Limits
from pycontrol.motion.trajectory import constant_speed, optimal, paper

CORNERS = [(0.35, 0.00), (0.41, 0.05), (0.28, 0.20), (0.35, 0.28)]
OBJECTIVE = Polyline(CORNERS)
DT = 1e-3  # command (hold) period [s]

MODEL = NominalModel(sign_smoothing=1e-3)  # the plant's v_fric


def run_on_plant(traj, *, fmu, tau_max=(2.0, 1.0), objective=None):
    """The nominal feedforward held over 1 ms on the plant, 4 samples per hold (the torque
    ripple of a held command peaks at the hold instants), 50 ms past the end: the FMU's
    own max |tau| / tau_max per joint, and the tool's distance from ``objective`` (default
    the trajectory's path) and from the trajectory's own path [m]."""
    run = drive(NominalInverse(MODEL), traj, params={"tau_max1": tau_max[0], "tau_max2": tau_max[1]},
                dt=DT, fmu=fmu, substeps=4, settle=0.05)
    ratio = np.abs(run.fine.tau).max(axis=0) / np.asarray(tau_max)
    tracking = traj.path.distance(run.fine.xy)
    contour = tracking if objective is None else objective.distance(run.fine.xy)
    return ratio, contour, tracking


VARIANTS = {"eps-2mm": (2e-3, (2.0, 1.0)), "eps-0.5mm": (5e-4, (2.0, 1.0)), "eps-2mm-tight": (2e-3, (1.0, 0.5))}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_raw_trajectory_saturates_and_loses_the_contour(fmu, variant):
    eps, tau_max = VARIANTS[variant]
    ratio, contour, _ = run_on_plant(constant_speed(OBJECTIVE, speed=0.2), tau_max=tau_max, fmu=fmu)
    assert np.max(ratio) >= 1 - 1e-9  # saturated
    assert np.max(contour) > eps + 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("law", [paper, optimal])
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_realizable_trajectories_stay_within_torque_and_contour(fmu, variant, law):
    eps, tau_max = VARIANTS[variant]
    limits = Limits(tau_max=tau_max, speed=0.2, command_period=DT)
    traj = law(RoundedPolyline(CORNERS, eps_max=eps), limits)
    ratio, contour, tracking = run_on_plant(traj, tau_max=tau_max, objective=OBJECTIVE, fmu=fmu)
    assert np.all(ratio < 1 - 1e-9)  # never saturated
    assert np.max(ratio) > 0.99  # and the limits are used
    assert np.max(contour) <= eps + 1e-5
    assert np.max(tracking) <= 1e-5


def test_a_plan_at_the_exact_limits_saturates_a_held_command(fmu):
    """Why the 1 ms-hold servo needs its ripple planned for: the minimum-time plan without
    it uses tau_max exactly, and the held command's torque ripple then reaches the limit."""
    traj = optimal(RoundedPolyline(CORNERS, eps_max=2e-3), Limits())
    ratio, _, _ = run_on_plant(traj, fmu=fmu)
    assert np.max(ratio) >= 1 - 1e-9
