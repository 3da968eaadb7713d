"""The limit-honouring time laws (paper, optimal) against independent oracles: toppra's
two discretizations bracketing the corner case's minimum time, Ipopt on the exact time objective, toppra,
finite differences, and the exact nominal torque on a fine time grid."""

import math

import numpy as np
import pytest

import toppra_oracle
from pycontrol.model.dynamics import NominalModel
from pycontrol.model.kinematics import KinematicsError
from pycontrol.motion.paths import Circle, TrainingCurve
from pycontrol.motion.polylines import Polyline, RoundedPolyline
from pycontrol.motion import time_optimal
from pycontrol.motion.phase_plane import LimitError, Limits, PathProblem
from pycontrol.motion.trajectory import Trajectory, PhasePlaneLaw, limit_usage, optimal, paper

CORNERS = [(0.35, 0.00), (0.41, 0.05), (0.28, 0.20), (0.35, 0.28)]  # Fig. 7 shifted (docs/paper-notes.md#fig7-corners)
PRINTED = [(0.35, 0.10), (0.41, 0.15), (0.28, 0.30), (0.35, 0.38)]  # Fig. 7 as printed
COULOMB_ONLY = NominalModel({"D1": 0.0, "D2": 0.0})  # toppra cannot take viscous friction

CASES = {
    "corner-2mm": (RoundedPolyline(CORNERS, eps_max=2e-3), Limits()),
    "corner-0.5mm": (RoundedPolyline(CORNERS, eps_max=5e-4), Limits()),
    "corner-2mm-tight": (RoundedPolyline(CORNERS, eps_max=2e-3), Limits(tau_max=(1.0, 0.5))),
    "corner-ac-rule": (RoundedPolyline(CORNERS, a_c_max=1.0, v_t_min=0.08), Limits()),
    "circle": (Circle((0.23, 0.20), 0.02), Limits()),
    "circle-cw-large": (Circle((0.25, 0.10), 0.05, direction="cw", start_angle=1.0), Limits(speed=0.3)),
}


def test_optimal_lands_between_toppras_two_discretizations_on_the_same_grid():
    """Fig. 7's corner path (eps 2 mm), tau_max (2, 1) N.m, v_s 0.2 m/s, on the model toppra
    can take (Coulomb friction, D = 0), all on one grid (ds 0.25 mm, tangent turn
    <= 0.005 rad per interval). The oracle is toppra (tests/toppra_oracle.py, its own
    constraint coefficients from a NumPy inverse dynamics) on our grid points:

    * collocation imposes the limits at each grid point s_i only, with that interval's
      sddot; our LP imposes them at s_i *and* at s_i+1 with the interval's sddot, so its
      feasible set is a subset of collocation's: T_collocation <= T_opt;
    * toppra's interpolation scheme imposes them at both ends too, reached by toppra's own
      reachability sweep; our LP is no slower: T_opt <= T_interpolation.

    The tolerance is the width of that bracket, which the grid sets (it shrinks linearly
    with ds): measured 2.06691 s <= 2.06802 s <= 2.06940 s here, 0.12 % wide; an optimal
    time 0.07 % longer than ours would leave it."""
    path, limits = RoundedPolyline(CORNERS, eps_max=2e-3), Limits(tau_max=(2.0, 1.0), speed=0.2)
    opt = optimal(path, limits, model=COULOMB_ONLY, ds=2.5e-4, angle=5e-3)
    kwargs = dict(tau_max=limits.tau_max, speed=limits.speed, model=COULOMB_ONLY)
    low = toppra_oracle.solve(path, opt.law.s, interpolation=False, **kwargs).duration
    high = toppra_oracle.solve(path, opt.law.s, interpolation=True, **kwargs).duration
    print(f"toppra collocation {low:.6f} s <= ours {opt.duration:.6f} s <= toppra interpolation {high:.6f} s "
          f"({opt.law.s.size} grid points)")
    assert high / low - 1 < 2e-3  # the bracket is narrow enough to mean something on this grid
    assert low <= opt.duration * (1 + 1e-9)
    assert opt.duration <= high * (1 + 1e-9)


def test_the_lp_solution_is_the_minimum_of_the_time_itself():
    """On the same constraints, Ipopt minimizing T = sum 2 ds / (sqrt b_i + sqrt b_i+1)
    reaches the profile of the LP that maximizes sum b (one iteration each)."""
    problem = PathProblem.build(RoundedPolyline(CORNERS, eps_max=2e-3), Limits(), ds=2e-3, angle=0.04)
    lp = time_optimal.solve(problem, max_iterations=1)
    nlp = time_optimal.solve(problem, objective="time", max_iterations=1)
    assert lp.duration == pytest.approx(nlp.duration, rel=1e-8)
    np.testing.assert_allclose(lp.b, nlp.b, atol=1e-8)


@pytest.fixture(scope="module", params=list(CASES))
def case(request):
    path, limits = CASES[request.param]
    opt = optimal(path, limits, model=COULOMB_ONLY)
    return request.param, path, limits, opt


def test_optimal_is_no_slower_than_paper(case):
    name, path, limits, opt = case
    assert opt.duration <= paper(path, limits, model=COULOMB_ONLY).duration * (1 + 1e-9)


def test_optimal_is_within_1_percent_of_toppra_and_honours_limits_where_toppra_may_not(case):
    name, path, limits, opt = case
    ref = toppra_oracle.solve(path, opt.law.s, tau_max=limits.tau_max, speed=limits.speed, model=COULOMB_ONLY)
    assert opt.duration <= 1.01 * ref.duration
    ours = limit_usage(opt, limits, model=COULOMB_ONLY, dt=2e-5)
    theirs = limit_usage(Trajectory(path, PhasePlaneLaw(ref.s, ref.b)), limits, model=COULOMB_ONLY, dt=2e-5)
    print(f"{name}: T_opt/T_toppra = {opt.duration / ref.duration:.5f}; toppra between its grid points: "
          f"max |tau|/tau_max = {theirs.torque_ratio.round(6)}, ours {ours.torque_ratio.round(6)}")
    assert ours.max_torque_ratio <= 1 + 1e-6 and ours.speed_ratio <= 1 + 1e-9


@pytest.mark.parametrize("law", [optimal, paper])
def test_full_model_limits_hold_on_a_fine_time_grid_and_motion_is_rest_to_rest(law):
    path, limits = CASES["corner-2mm"]
    traj = law(path, limits)  # viscous and Coulomb friction
    usage = limit_usage(traj, limits, dt=2e-5)
    assert usage.max_torque_ratio <= 1 + 1e-6
    assert usage.max_torque_ratio >= 0.999  # the torque limits are what bounds the time
    assert usage.speed_ratio <= 1 + 1e-9
    ends = traj(np.array([0.0, traj.duration]))
    np.testing.assert_allclose(ends.qd, 0.0, atol=1e-12)
    np.testing.assert_allclose(ends.p, np.array(CORNERS)[[0, -1]], atol=1e-12)


def test_phase_plane_trajectory_derivatives_match_finite_differences():
    traj = optimal(*CASES["corner-2mm"])
    nodes = traj.law.node_times
    h = 1e-6
    rng = np.random.default_rng(11)
    t = rng.uniform(0, traj.duration, 400)
    t = t[np.min(np.abs(t[:, None] - nodes[None]), axis=1) > 3 * h]  # sddot is constant between nodes
    x, xp, xm = traj(t), traj(t + h), traj(t - h)
    np.testing.assert_allclose(x.qd, (xp.q - xm.q) / (2 * h), atol=1e-7)
    np.testing.assert_allclose(x.qdd, (xp.qd - xm.qd) / (2 * h), atol=1e-5)
    np.testing.assert_allclose(x.v, (xp.p - xm.p) / (2 * h), atol=1e-9)
    np.testing.assert_allclose(x.a, (xp.v - xm.v) / (2 * h), atol=1e-6)


def test_paper_law_has_the_papers_shape():
    path, limits = CASES["corner-2mm"]
    traj = paper(path, limits)
    law = traj.law
    for arc in law.arcs:  # uniform circular motion at v_t = sqrt(A_c,max r), eqs. 9-10
        assert arc.speed == pytest.approx(min(math.sqrt(law.a_c_max * arc.radius), limits.speed), rel=1e-12)
        inside = (law.s >= arc.s_start) & (law.s <= arc.s_end)
        np.testing.assert_allclose(np.sqrt(law.b[inside]), arc.speed, rtol=1e-12)
    # straight lines: at the assigned speed between P1 and P2; elsewhere each grid interval
    # accelerates as hard as the torques allow, one joint at its limit in the interval
    nodes = law.node_times
    inside = nodes[:-1, None] + np.diff(nodes)[:, None] * np.linspace(0, 1 - 1e-9, 9)[None]  # in interval i
    x = traj(inside.ravel())
    tau = NominalModel().inverse(x.q, x.qd, x.qdd)["torque"].reshape(*inside.shape, 2)
    use = np.max(np.abs(tau), axis=1) / np.array(limits.tau_max)
    on_line = np.ones(law.s.size - 1, bool)
    for arc in law.arcs:
        on_line &= (law.s[1:] <= arc.s_start + 1e-12) | (law.s[:-1] >= arc.s_end - 1e-12)
    cruising = (law.b[:-1] >= limits.speed ** 2 * (1 - 1e-9)) & (law.b[1:] >= limits.speed ** 2 * (1 - 1e-9))
    joining = np.zeros_like(cruising)  # intervals where the law reaches v_s or an arc's v_t
    cap = np.concatenate([[limits.speed ** 2], [a.speed ** 2 for a in law.arcs]])
    for value in cap:
        at = np.isclose(law.b, value, rtol=1e-9)
        joining |= at[:-1] ^ at[1:]
    assert np.any(on_line & cruising)  # v_s is reached on the long segment (P1 .. P2)
    pushing = on_line & ~cruising & ~joining
    assert np.all(np.max(use[pushing], axis=1) > 1 - 1e-3)


def test_acceleration_limit_is_honoured():
    path, _ = CASES["corner-2mm"]
    limits = Limits(acceleration=0.5)
    traj = optimal(path, limits)
    usage = limit_usage(traj, limits, dt=2e-5)
    assert usage.acceleration_ratio <= 1 + 1e-6 and usage.acceleration_ratio > 0.99
    assert traj.duration > optimal(path, Limits()).duration


@pytest.mark.parametrize("make, error, message", [
    (lambda: optimal(RoundedPolyline(CORNERS, eps_max=2e-3), model=NominalModel({"mu1": 2.5})), LimitError,
     r"tau_max1 = 2 N.m does not exceed the Coulomb \(static\) friction mu1 = 2.5 N.m"),
    (lambda: paper(RoundedPolyline(CORNERS, eps_max=2e-3), Limits(tau_max=(2.0, 1e-4))), LimitError,
     "tau_max2 = 0.0001 N.m does not exceed"),
    (lambda: optimal(Polyline(CORNERS)), LimitError, r"sharp corner at s = 0\.0781\d* m \(0\.41, 0\.05\) m"),
    (lambda: optimal(RoundedPolyline(PRINTED, eps_max=2e-3)), KinematicsError,
     r"\(0\.35, 0\.38\) m is 0\.5166 m from the base"),
    (lambda: paper(RoundedPolyline(CORNERS, eps_max=2e-3), a_c_max=5.0), LimitError,
     r"a_c_max = 5 m/s\^2 asks v_t = .* on corner 1 \(0\.41, 0\.05\) m, radius 4\.672 mm, but the torque"),
    (lambda: paper(TrainingCurve((0.3, 0.2))), LimitError, "straight lines and circular arcs"),
    (lambda: paper(RoundedPolyline(CORNERS, eps_max=2e-3), Limits(torque_rate=10.0)), LimitError,
     "torque_rate is honoured by the optimal law only"),
    (lambda: Limits(tau_max=(2.0, -1.0)), LimitError, r"tau_max = \(2\.0, -1\.0\)"),
    (lambda: Limits(speed=0.0), LimitError, "speed = 0.0: must be a finite number > 0"),
    (lambda: Limits(command_period=float("nan")), LimitError, "command_period = nan"),
])
def test_impossible_requests_are_named(make, error, message):
    with pytest.raises(error, match=message):
        make()


def test_torque_rate_limit_is_honoured_between_nodes():
    path, _ = CASES["corner-2mm"]
    limits = Limits(torque_rate=100.0)
    traj = optimal(path, limits, ds=2e-3, angle=0.04)
    free = optimal(path, Limits(), ds=2e-3, angle=0.04)
    nodes = traj.law.node_times[:-1]
    x = traj(nodes + 1e-12)  # each interval's start, with that interval's path acceleration
    tau = NominalModel().inverse(x.q, x.qd, x.qdd)["torque"]
    rate = np.abs(np.diff(tau, axis=0)) / np.diff(nodes)[:, None]
    assert np.max(rate) <= 100.0 * (1 + 1e-5)
    assert traj.duration > free.duration
    assert limit_usage(traj, limits, dt=2e-5).max_torque_ratio <= 1 + 1e-6


def test_paper_law_switch_points_bracket_the_assigned_speed():
    path, limits = CASES["corner-2mm"]
    traj = paper(path, limits)
    assert len(traj.law.lines) == 3
    for line in traj.law.lines:
        assert line.s_start < line.p1 < line.p2 < line.s_end and line.reaches_speed
        inside = (traj.law.s >= line.p1) & (traj.law.s <= line.p2)
        np.testing.assert_allclose(np.sqrt(traj.law.b[inside]), limits.speed, rtol=1e-9)
        before = (traj.law.s > line.s_start) & (traj.law.s < line.p1)
        assert np.all(np.sqrt(traj.law.b[before]) < limits.speed)


def test_a_tight_corner_whose_first_margins_exceed_a_torque_limit_is_still_timed():
    """Found by tests/test_scenario_fuzz.py: with a command period, the hold-ripple margin
    measured at the first, fast, iterate on corners rounded to 0.1 mm exceeded
    tau_max1 = 0.5 N.m itself; applied whole it left no timing (HiGHS: Infeasible). The
    slower iterates need less, and the limits hold on a fine time grid."""
    path = RoundedPolyline([[0.03125, 0.25], [-0.015625, 0.2770632938682637], [-0.015625, 0.2229367061317363]],
                           eps_max=1e-4)
    limits = Limits(tau_max=(0.5, 1.0), speed=0.25, command_period=1e-3)
    traj = optimal(path, limits)
    usage = limit_usage(traj, limits, dt=2e-5)
    assert math.isfinite(traj.duration) and usage.max_torque_ratio <= 1 + 1e-6 and usage.speed_ratio <= 1 + 1e-9


def test_a_stored_solution_is_the_fresh_solve_and_another_problem_is_solved_anew(tmp_path):
    from pycontrol.cache import Cache

    cache = Cache(tmp_path)
    path = RoundedPolyline(CORNERS, eps_max=2e-3)
    problem = PathProblem.build(path, Limits())
    fresh = time_optimal.solve(problem, reuse=False)
    first, again = (time_optimal.solve(problem, cache=cache) for _ in range(2))
    assert (fresh.reused, first.reused, again.reused) == (False, False, True)
    np.testing.assert_array_equal(again.b, fresh.b)
    np.testing.assert_array_equal(again.s, fresh.s)
    assert (again.duration, again.iterations, again.solver) == (fresh.duration, fresh.iterations, fresh.solver)
    # anything the problem is made of keys it: a limit, a friction level, the solver's options
    others = [PathProblem.build(path, Limits(tau_max=(2.0, 0.9))),
              PathProblem.build(path, Limits(), model=NominalModel({"D1": 0.0})),
              PathProblem.build(RoundedPolyline(CORNERS, eps_max=1e-3), Limits())]
    assert not any(time_optimal.solve(other, cache=cache).reused for other in others)
    assert not time_optimal.solve(problem, cache=cache, tolerance=1e-7).reused
    assert len(cache.entries()) == 5


def test_a_cache_folder_that_cannot_be_made_still_gives_the_solution(tmp_path):
    """A cache root under a file (no folder can be made there, even as root, as in a
    read-only home): solved in memory, the same profile as a fresh solve, no error."""
    from pycontrol.cache import Cache

    (tmp_path / "a-file").write_text("")
    problem = PathProblem.build(Circle((0.23, 0.20), 0.02), Limits())
    got = time_optimal.solve(problem, cache=Cache(tmp_path / "a-file" / "cache"))
    np.testing.assert_array_equal(got.b, time_optimal.solve(problem, reuse=False).b)
    assert not got.reused
