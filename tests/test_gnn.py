"""The network of eq. 16 and its appendix initialization (issue 4), against hand-derived
series, finite differences and the nominal model; files; bad input."""

import json
import math

import numpy as np
import pytest

from pycontrol.control.artifacts import load_artifact
from pycontrol.errors import ContourError
from pycontrol.model.dynamics import NominalModel
from pycontrol.learning.network import (FEATURES, GaussianNetwork, GnnError, JointNetwork, appendix_weight, choose_z_max,
                           features, initial_network, linearization_error, subnetwork)
from pycontrol.motion.paths import Circle, TrainingCurve
from pycontrol.motion.trajectory import fixed_period

CENTRE = (0.28, 0.12)


@pytest.fixture(scope="module")
def training_motion():
    return fixed_period(TrainingCurve(CENTRE, 0.02, harmonic=2), period=10.0).sample(1e-3)


def test_subnetwork_slope_at_zero_is_a():
    """A.2-A.4: the two-unit sub-network is a z near z = 0 (central differences)."""
    for a, z_max in ((1.0, 2.0), (7.7e-4, 0.3), (2.6e-3, 0.05)):
        h = 1e-6 * z_max
        slope = (subnetwork(h, a=a, z_max=z_max) - subnetwork(-h, a=a, z_max=z_max)) / (2 * h)
        assert slope == pytest.approx(a, rel=1e-9)


def test_linearization_error_follows_the_taylor_series():
    """Hand series of exp(-c x^2/2) sinh(c x)/(c x) - 1, c = 1/0.57^2."""
    c = 1 / 0.57 ** 2
    x = np.array([0.01, 0.02, 0.05])
    series = (c * c / 6 - c / 2) * x ** 2 + (c ** 4 / 120 - c ** 3 / 12 + c * c / 8) * x ** 4
    np.testing.assert_allclose(linearization_error(x), series, rtol=2e-3)
    z_max = 3.0
    np.testing.assert_allclose(subnetwork(x * z_max, a=2.0, z_max=z_max) / (2.0 * x * z_max) - 1,
                               linearization_error(x), rtol=0, atol=1e-13)  # cancellation in phi


def test_output_falls_to_zero_outside_the_range():
    """The appendix's limiting: beyond ~3 Z_max the sub-network's output is < 1 % of a Z_max."""
    z = np.array([3.0, 4.0, 10.0])
    assert np.all(np.abs(subnetwork(z, a=1.0, z_max=1.0)) < 0.01)
    assert np.all(np.abs(subnetwork(-z, a=1.0, z_max=1.0)) < 0.01)


def test_appendix_weight_formula():
    assert appendix_weight(1.0, 1.0) == pytest.approx(0.57 ** 2 * math.exp(1 / (2 * 0.57 ** 2)) / 2)


@pytest.mark.parametrize("ratio", [10.0, 20.0, 50.0])
def test_initialization_reproduces_the_nominal_inverse(training_motion, ratio):
    """The appendix's claim, checked with a stated error: on the training range the
    untrained network is eq. 12 up to each element's linearization error
    a_e max|z_e| (0.0400 x^2 + 0.5 x^4), x = 1/ratio, plus the neutral factors (< 1e-9)."""
    s = training_motion
    nominal = NominalModel(sign_smoothing=1e-3)
    z = features(nominal, s.q, s.qd, s.qdd)
    net = initial_network(nominal, choose_z_max(z, ratio=ratio))
    error = np.abs(net.command(s.q, s.qd, s.qdd) - nominal.inverse(s.q, s.qd, s.qdd)["u"]).max(axis=0)
    x = 1 / ratio
    contributions = (nominal.linear_coefficients() * np.abs(z).max(axis=0)).sum(axis=1)
    bound = contributions * (0.0400 * x ** 2 + 0.5 * x ** 4)
    assert np.all(error <= bound + 1e-9)
    assert np.all(error >= 0.3 * bound)  # the bound is the actual size, not a loose cap
    # relative to the command itself: 1e-4 at ratio 20 (q_j dominates u_j)
    rel = error / np.abs(nominal.inverse(s.q, s.qd, s.qdd)["u"]).max(axis=0)
    assert np.all(rel <= 0.0400 * x ** 2 * 1.01)


def test_initial_network_layout():
    nominal = NominalModel()
    fc = initial_network(nominal, np.ones((2, 5)))
    nfc = initial_network(nominal, np.ones((2, 4)), friction=False)
    assert fc.inputs == FEATURES and nfc.inputs == FEATURES[:4]
    assert [j.n_units for j in fc.joints] == [10, 10] and [j.n_units for j in nfc.joints] == [8, 8]
    unit = fc.joints[0]
    # unit 2 is the positive unit of the qd sub-network: mu = +Z_max, sigma = 0.57 Z_max there
    assert unit.mu[2, 1] == 1.0 and unit.sigma[2, 1] == pytest.approx(0.57)
    assert unit.mu[3, 1] == -1.0 and unit.w[3] == -unit.w[2]
    assert np.all(unit.mu[2, [0, 2, 3, 4]] == 0) and np.all(unit.sigma[2, [0, 2, 3, 4]] == 1e3)
    np.testing.assert_array_equal(unit.h, np.tile(np.eye(5), (10, 1, 1)))


def test_network_form_against_a_direct_evaluation():
    """Eq. 16 written out in NumPy for random unit parameters (full symmetric h)."""
    rng = np.random.default_rng(3)
    units, n = 4, 5
    a = rng.normal(size=(units, n, n))
    h = a @ np.swapaxes(a, 1, 2) + np.eye(n)
    net = JointNetwork(mu=rng.normal(size=(units, n)), sigma=rng.uniform(0.5, 2, (units, n)), h=h,
                       w=rng.normal(size=units))
    gn = GaussianNetwork(joints=(net, net), inputs=FEATURES, z_max=np.ones((2, n)), nominal_parameters={})
    z = rng.normal(size=(7, 2, n))
    expected = np.zeros((7, 2))
    for k in range(7):
        for j in range(2):
            for i in range(units):
                r = (z[k, j] - net.mu[i]) / net.sigma[i]
                expected[k, j] += net.w[i] * math.exp(-0.5 * sum(net.h[i, t, m] * r[t] * r[m]
                                                                  for t in range(n) for m in range(n)))
    np.testing.assert_allclose(gn.evaluate(z), expected, rtol=1e-12)


def test_save_load_roundtrip_is_exact_and_deterministic(tmp_path):
    nominal = NominalModel({"D1": 8.0, "D2": 8.0}, sign_smoothing=1e-3)
    net = initial_network(nominal, np.full((2, 5), 0.3), metadata={"case": "case2", "seed": 7})
    path = net.save(tmp_path / "net.json")
    back = load_artifact(path, expect=GaussianNetwork)
    z = np.random.default_rng(0).normal(size=(50, 2, 5)) * 0.1
    np.testing.assert_array_equal(back.evaluate(z), net.evaluate(z))
    assert back.nominal_parameters == net.nominal_parameters and back.nominal_parameters["D1"] == 8.0
    assert back.metadata == {"case": "case2", "seed": 7} and back.sign_smoothing == 1e-3
    again = back.save(tmp_path / "again.json")
    assert again.read_bytes() == path.read_bytes()


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.pop("joints"), "missing key"),
    (lambda d: d.update(format="other/1"), "format"),
    (lambda d: d["joints"][0]["sigma"][0].__setitem__(0, -1.0), "sigma must be > 0"),
    (lambda d: d["joints"][1]["h"][0][0].__setitem__(1, 5.0), "not symmetric"),
    (lambda d: d["joints"][1]["h"][0].__setitem__(0, [1, 5, 0, 0, 0])
     or d["joints"][1]["h"][0].__setitem__(1, [5, 1, 0, 0, 0]), "indefinite"),
    (lambda d: d["nominal_parameters"].update(m2=-2.0), "m2"),
])
def test_bad_files_are_refused_with_a_reason(tmp_path, mutate, message):
    data = initial_network(NominalModel(), np.ones((2, 5))).to_dict()
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ContourError, match=message) as info:
        load_artifact(path, expect=GaussianNetwork)
    assert str(path) in str(info.value)


def test_unreadable_file(tmp_path):
    (tmp_path / "x.json").write_text("{not json")
    with pytest.raises(ContourError, match="not JSON"):
        load_artifact(tmp_path / "x.json")
    with pytest.raises(ContourError, match="cannot read"):
        load_artifact(tmp_path / "missing.json")


def test_bad_inputs_are_named():
    net = initial_network(NominalModel(), np.ones((2, 5)))
    q = np.zeros((5, 2))
    qd = q.copy()
    qd[3, 1] = np.nan
    with pytest.raises(GnnError, match=r"qd has non-finite values at \(sample, joint\) \[\[3, 1\]\]"):
        net.command(q, qd, q)
    with pytest.raises(GnnError, match=r"z must be \(N, 2, 5\)"):
        net.evaluate(np.zeros((5, 2, 4)))
    with pytest.raises(GnnError, match="input\\(s\\) f of joint 1, f of joint 2 are zero"):
        choose_z_max(np.concatenate([np.ones((3, 2, 4)), np.zeros((3, 2, 1))], axis=2))


def test_circle_lies_within_the_training_range(training_motion):
    """The design choice behind the generalization test: the training curve (harmonic 2)
    spans the test circle's range in every input of every joint, up to 8 % of that
    input's span (the curve dips to 0.8 R inside the circle in places: q1, q2 and i1 of the
    circle reach up to 7 % beyond it: the network extrapolates a little there)."""
    nominal = NominalModel(sign_smoothing=1e-3)
    s = training_motion
    c = fixed_period(Circle(CENTRE, 0.02), period=10.0).sample(1e-3)
    zt, zc = features(nominal, s.q, s.qd, s.qdd), features(nominal, c.q, c.qd, c.qdd)
    span = zt.max(axis=0) - zt.min(axis=0)
    beyond = np.maximum(zt.min(axis=0) - zc.min(axis=0), zc.max(axis=0) - zt.max(axis=0)) / span
    assert np.all(beyond <= 0.08), beyond
