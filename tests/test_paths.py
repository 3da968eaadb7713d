"""Paths against independent oracles: finite differences of the points, brute-force
distances on dense samples, hand-derived geometry of eq. 8 and the literal eq. 19."""

import math
import re
import warnings

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from pycontrol.motion.paths import Circle, PathError, TrainingCurve
from pycontrol.motion.polylines import Polyline, RoundedPolyline

CORNERS = [(0.35, 0.00), (0.41, 0.05), (0.28, 0.20), (0.35, 0.28)]  # Fig. 7 shifted (docs/paper-notes.md#fig7-corners)

PATHS = {
    "circle": Circle((0.3, 0.2), 0.02),
    "circle-cw": Circle((0.25, 0.1), 0.05, direction="cw", start_angle=1.0),
    "training": TrainingCurve((0.3, 0.2), 0.02),
    "training-cw-h-2": TrainingCurve((0.2, 0.25), 0.03, harmonic=-2, ratio=0.3, direction="cw"),
    "rounded-eps": RoundedPolyline(CORNERS, eps_max=0.002),
    "rounded-ac": RoundedPolyline(CORNERS, a_c_max=2.0, v_t_min=0.1),
}


def _inner_points(path, n=200):
    """Arc lengths away from breakpoints (where p'' may jump)."""
    s = np.linspace(0, path.length, n)
    b = path.breakpoints
    return s[np.min(np.abs(s[:, None] - b[None]), axis=1) > 1e-4]


@pytest.mark.parametrize("name", list(PATHS))
def test_derivatives_match_finite_differences(name):
    path = PATHS[name]
    s = _inner_points(path)
    h = 2e-7
    e, ep, em = path.evaluate(s), path.evaluate(s + h), path.evaluate(s - h)
    np.testing.assert_allclose(e.dp, (ep.p - em.p) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(e.ddp, (ep.dp - em.dp) / (2 * h), atol=1e-5 * np.abs(e.ddp).max() + 1e-7)
    np.testing.assert_allclose(np.hypot(*e.dp.T), 1.0, atol=1e-13)  # arc length parameter


@pytest.mark.parametrize("name", list(PATHS))
def test_length_is_the_sum_of_fine_chords_and_path_is_continuous(name):
    path = PATHS[name]
    p = path.evaluate(np.linspace(0, path.length, 200001)).p
    chords = np.hypot(*np.diff(p, axis=0).T)
    assert np.sum(chords) == pytest.approx(path.length, rel=1e-9)
    assert chords.max() < 1.01 * path.length / 200000  # no jumps anywhere
    if path.closed:
        np.testing.assert_allclose(p[0], p[-1], atol=1e-14)


@pytest.mark.parametrize("name", list(PATHS))
def test_distance_matches_brute_force(name):
    """Nearest of dense samples, refined by SciPy's bounded scalar minimizer."""
    path = PATHS[name]
    grid = np.linspace(0, path.length, 100001)
    dense = path.evaluate(grid).p
    rng = np.random.default_rng(5)
    on = path.evaluate(rng.uniform(0, path.length, 60)).p
    x = np.vstack([on + rng.normal(0, 0.003, on.shape), on + rng.normal(0, 3e-6, on.shape)])
    gaps = np.hypot(x[:, None, 0] - dense[None, :, 0], x[:, None, 1] - dense[None, :, 1])
    nearest = np.argmin(gaps, axis=1)
    step = grid[1]
    brute = []
    for xi, k in zip(x, nearest):
        lo, hi = max(0.0, grid[k] - step), min(path.length, grid[k] + step)
        res = minimize_scalar(lambda s: np.sum((path.evaluate([s]).p[0] - xi) ** 2), bounds=(lo, hi),
                              method="bounded", options={"xatol": 1e-14})
        brute.append(math.sqrt(min(res.fun, np.sum((dense[k] - xi) ** 2))))
    np.testing.assert_allclose(path.distance(x), brute, atol=1e-11)
    np.testing.assert_allclose(path.distance(on), 0.0, atol=1e-12)


@pytest.mark.parametrize("name", list(PATHS))
def test_extreme_points_bound_the_radius(name):
    path = PATHS[name]
    r = np.hypot(*path.evaluate(np.linspace(0, path.length, 100001)).p.T)
    re = np.hypot(*path.extreme_points().T)
    assert re.min() <= r.min() + 1e-12 and re.max() >= r.max() - 1e-12


def test_circle_is_eq_20():
    c = Circle((0.3, 0.2), 0.02)
    a = np.linspace(0, 2 * math.pi, 9)
    np.testing.assert_allclose(c.evaluate(0.02 * a).p, np.column_stack([0.3 + 0.02 * np.cos(a),
                                                                         0.2 + 0.02 * np.sin(a)]), atol=1e-15)
    cw = Circle((0.3, 0.2), 0.02, direction="cw", start_angle=math.pi / 2)
    np.testing.assert_allclose(cw.evaluate([0.0, 0.01 * math.pi]).p, [[0.3, 0.22], [0.32, 0.2]], atol=1e-15)


def test_training_curve_with_harmonic_1_is_the_printed_eq_19():
    """As printed, eq. 19 is a circle of radius 1.2 R."""
    tc = TrainingCurve((0.3, 0.2), 0.02, harmonic=1)
    assert tc.length == pytest.approx(2 * math.pi * 0.024, rel=1e-14)
    np.testing.assert_allclose(tc.distance(Circle((0.3, 0.2), 0.024).sample(1e-3).p), 0.0, atol=1e-15)


def test_training_curve_phase_is_eq_19_with_harmonic():
    tc = TrainingCurve((0.3, 0.2), 0.02, harmonic=3)
    phi = np.linspace(0, 2 * math.pi, 13)
    s, ds, dds = tc.arc_length_at_phase(phi)
    expected = np.column_stack([0.3 + 0.02 * np.cos(phi) + 0.004 * np.cos(3 * phi),
                                0.2 + 0.02 * np.sin(phi) + 0.004 * np.sin(3 * phi)])
    np.testing.assert_allclose(tc.evaluate(s).p, expected, atol=1e-14)
    h = 1e-5
    plus, minus = tc.arc_length_at_phase(phi + h), tc.arc_length_at_phase(phi - h)
    np.testing.assert_allclose(ds, (plus[0] - minus[0]) / (2 * h), rtol=1e-9)
    np.testing.assert_allclose(dds, (plus[1] - minus[1]) / (2 * h), atol=1e-9)


def test_corner_arcs_follow_eq_8():
    path = RoundedPolyline(CORNERS, eps_max=0.002)
    p = np.array(CORNERS)
    for corner in path.corners:
        d_in = p[corner.index] - p[corner.index - 1]
        d_out = p[corner.index + 1] - p[corner.index]
        turn = math.atan2(d_in[0] * d_out[1] - d_in[1] * d_out[0], d_in @ d_out)
        half = abs(turn) / 2
        assert corner.turn == pytest.approx(turn, abs=1e-14)
        assert corner.radius == pytest.approx(0.002 * math.cos(half) / (1 - math.cos(half)), rel=1e-13)
        # the corner error is the vertex's distance to the arc: the arc passes eps from the vertex
        assert path.distance(corner.vertex[None])[0] == pytest.approx(0.002, rel=1e-12)
        # the arc's ends are the tangent points on both segments, and the arc has the radius
        a, b = path.evaluate([corner.s_start, corner.s_end]).p
        assert np.hypot(*(a - corner.vertex)) == pytest.approx(corner.tangent_length, rel=1e-12)
        assert np.hypot(*(b - corner.vertex)) == pytest.approx(corner.tangent_length, rel=1e-12)
        curvature = np.hypot(*path.evaluate([(corner.s_start + corner.s_end) / 2]).ddp[0])
        assert curvature == pytest.approx(1 / corner.radius, rel=1e-12)
    np.testing.assert_allclose(path.evaluate([0.0, path.length]).p, p[[0, -1]], atol=1e-15)


def test_a_c_rule_gives_one_radius_and_eq_8_errors():
    path = RoundedPolyline(CORNERS, a_c_max=2.0, v_t_min=0.1)
    for corner in path.corners:
        half = abs(corner.turn) / 2
        assert corner.radius == pytest.approx(0.1 ** 2 / 2.0)
        assert corner.error == pytest.approx(0.005 * (1 - math.cos(half)) / math.cos(half))


def test_raw_polyline_keeps_the_corners():
    raw = Polyline(CORNERS)
    assert raw.length == pytest.approx(sum(math.dist(a, b) for a, b in zip(CORNERS[:-1], CORNERS[1:])))
    np.testing.assert_allclose(raw.distance(np.array(CORNERS)), 0.0, atol=1e-16)


@pytest.mark.parametrize("make, message", [
    (lambda: RoundedPolyline([(0.3, 0.0), (0.3, 0.0), (0.3, 0.1)], eps_max=1e-3),
     r"points 0 and 1 repeat \(0\.3, 0\) m: zero-length segment 0-1"),
    (lambda: Polyline([(0.3, 0.0), (0.35, 0.1), (0.35, 0.1)]), "zero-length segment 1-2"),
    (lambda: RoundedPolyline([(0.3, 0.0), (0.35, 0.0), (0.35, 0.005), (0.30, 0.005)], eps_max=2e-3),
     r"segment 1-2 .* is 5 mm long, but its corner arcs need .* the largest that fits is 1\.036 mm"),
    (lambda: RoundedPolyline([(0.3, 0.0), (0.3, 0.1), (0.3, 0.05)], eps_max=1e-3), "turns back on itself"),
    (lambda: RoundedPolyline(CORNERS), "give either eps_max, or a_c_max together with v_t_min"),
    (lambda: RoundedPolyline(CORNERS, eps_max=1e-3, a_c_max=1.0, v_t_min=0.1), "give either eps_max"),
    (lambda: RoundedPolyline(CORNERS, a_c_max=1.0), "give either eps_max"),
    (lambda: RoundedPolyline(CORNERS, eps_max=-1.0), "eps_max = -1.0: must be finite and > 0"),
    (lambda: Polyline([(0.3, 0.0)]), r"N >= 2"),
    (lambda: Polyline([(0.3, 0.0), (float("nan"), 0.1)]), "point 1 = .* is not finite"),
    (lambda: Circle((0.3, 0.2), 0.0), "radius = 0.0: must be finite and > 0"),
    (lambda: Circle((0.3, 0.2), 0.02, direction="left"), "direction = 'left'"),
    (lambda: TrainingCurve((0.3, 0.2), 0.02, harmonic=5), "cusps"),
    (lambda: TrainingCurve((0.3, 0.2), 0.02, harmonic=1.5), "non-zero integer"),
])
def test_degenerate_input_is_named(make, message):
    with pytest.raises(PathError, match=message):
        make()


def test_open_path_refuses_arc_lengths_outside():
    with pytest.raises(PathError, match=r"s = 1\.0 m is outside the path"):
        Polyline(CORNERS).evaluate([0.1, 1.0])
    c = Circle((0.3, 0.2), 0.02)  # closed: wraps
    np.testing.assert_allclose(c.evaluate([c.length + 0.01]).p, c.evaluate([0.01]).p, atol=1e-15)


@pytest.mark.parametrize("offset", [1e-6, 1e-10])
def test_a_nearly_straight_corner_too_slight_to_round_is_refused_with_the_error_that_fits(offset):
    """A point ``offset`` [m] off the straight line: the arc of eq. 8 with eps_max needs far
    more than the 10 mm segments. The error says how large a corner error fits, against the
    hand-derived ``L tan(d/4)`` (the tangent length L = r tan(d/2), eps = r (1 - cos(d/2)) /
    cos(d/2)); before 1 - cos(d/2) was computed without cancellation, a turn of 2e-8 rad gave
    a division by zero and "need inf mm, the largest that fits is 0 mm"."""
    points = [(0.0, 0.0), (0.01, offset), (0.02, 0.0)]
    half = math.atan2(offset, 0.01)  # half the turn, d/2
    fits_mm = math.hypot(0.01, offset) * math.tan(half / 2) * 1e3
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(PathError, match="corner arcs need") as caught:
            RoundedPolyline(points, eps_max=1e-4)
    said = float(re.search(r"the largest that fits is ([0-9.e+-]+) mm", str(caught.value)).group(1))
    assert said == pytest.approx(fits_mm, rel=1e-3)
