"""Teaching patterns and fits (issues 4 and 9): exact Jacobians against finite
differences, the compiled kernels against CasADi's virtual machine and finite
differences, recovery of a known inverse, generalization from the training curve to the
circle on the plant, bit-identical fits across processes, rebuilt cached kernels, and
clear errors for bad patterns or a diverging fit."""

import hashlib
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pycontrol.control.teaching import learn
from pycontrol.learning.joint import _free_mask, _from_theta, _layout, _Residuals, _to_theta
from pycontrol.learning.lm import KERNEL_BLOCK, _Linearization
from pycontrol.learning.patterns import TeachingPatterns, TrainingError
from pycontrol.learning.training import fit
from pycontrol.learning.network import choose_z_max, features, initial_network
from pycontrol.model.dynamics import NominalModel
from pycontrol.motion.paths import Circle, TrainingCurve
from pycontrol.motion.trajectory import fixed_period

CENTRE = (0.28, 0.12)
NOMINAL = NominalModel(sign_smoothing=1e-3)


def training_and_test_curves():
    train = fixed_period(TrainingCurve(CENTRE, 0.02, harmonic=2), period=10.0)
    test = fixed_period(Circle(CENTRE, 0.02), period=10.0)
    return train, test


def ideal_patterns(train):
    """Patterns of an ideal plant that is exactly the nominal model (eq. 12 as oracle)."""
    s = train.sample(2e-3)
    return TeachingPatterns(t=s.t, q=s.q, qd=s.qd, qdd=s.qdd, u=NOMINAL.inverse(s.q, s.qd, s.qdd)["u"])


@pytest.fixture(scope="module")
def curves():
    return training_and_test_curves()


@pytest.fixture(scope="module")
def exact_patterns(curves):
    return ideal_patterns(curves[0])


def _network(curves, ratio=20.0, friction=True):
    s = curves[0].sample(1e-3)
    return initial_network(NOMINAL, choose_z_max(features(NOMINAL, s.q, s.qd, s.qdd, friction=friction),
                                                 ratio=ratio), friction=friction)


@pytest.mark.parametrize("layout", ["cholesky", "diagonal", "paper"])
def test_jacobian_matches_finite_differences(curves, layout):
    """CasADi's exact Jacobian in each fitting parameterization against central differences
    of the network evaluated the other way: mapped back to (mu, sigma, h, w) and run
    through eq. 16."""
    net = _network(curves)
    joint = 1
    s = curves[1].sample(0.5)
    z = features(NOMINAL, s.q, s.qd, s.qdd)[:, joint, :]
    scale = net.z_max[joint]
    rng = np.random.default_rng(5)
    theta = _to_theta(net.joints[joint], layout, scale)
    theta = theta * (1 + 0.01 * rng.standard_normal(theta.size))  # off the symmetric start
    res = _Residuals(layout, net.joints[joint], z, np.zeros(len(z)), scale)
    _, jac = res.residual_and_jacobian(theta)
    jac = jac.copy()

    def output(th):
        joints = list(net.joints)
        joints[joint] = _from_theta(th, layout, net.joints[joint], scale)
        full = net.with_joints(joints)
        return full.evaluate(features(NOMINAL, s.q, s.qd, s.qdd))[:, joint]

    columns = rng.choice(theta.size, 25, replace=False)
    for c in columns:
        h = 1e-6 * max(abs(theta[c]), 1e-2)  # zero entries (off-diagonal h) need a real step
        up, down = theta.copy(), theta.copy()
        up[c] += h
        down[c] -= h
        fd = (output(up) - output(down)) / (2 * h)
        np.testing.assert_allclose(jac[:, c], fd, rtol=1e-5, atol=1e-7 * np.abs(jac).max(),
                                   err_msg=f"column {c}")


def test_lm_recovers_a_known_inverse_and_generalizes(curves, exact_patterns):
    """From the appendix start (error ~1e-4 rad), the batch fit finds eq. 12 on the training
    curve and holds it on the circle it never saw."""
    net = _network(curves)
    result = fit(net, exact_patterns, max_patterns=1000)  # 1000 of 5001: enough, and half the time
    assert all(j.rms_initial > 1e-5 for j in result.joints)
    assert all(j.rms_final < 1e-8 for j in result.joints)
    c = curves[1].sample(1e-3)
    error = result.network.command(c.q, c.qd, c.qdd) - NOMINAL.inverse(c.q, c.qd, c.qdd)["u"]
    # 5e-7 rad of command is ~1e-4 mm at the tool: a twentieth of the Table 1 goal
    assert np.sqrt(np.mean(error ** 2, axis=0)).max() < 5e-7
    for joint in result.network.joints:  # the correlation matrices stay positive semi-definite
        assert np.linalg.eigvalsh(joint.h).min() > -1e-12


def _digest(net, patterns):
    return hashlib.sha1(json.dumps(fit(net, patterns, max_iterations=20).network.to_dict(),
                                   sort_keys=True).encode()).hexdigest()


def test_fit_is_deterministic(curves, exact_patterns):
    """Same patterns, same network, bit for bit, also when other fits (another network
    size) ran in between (a JIT-compiled evaluation once failed exactly this)."""
    fc, nfc = _network(curves), _network(curves, friction=False)
    runs = [(_digest(fc, exact_patterns), _digest(nfc, exact_patterns)) for _ in range(2)]
    assert len(set(runs)) == 1


def test_fit_is_bit_identical_in_another_process(curves, exact_patterns):
    """A fresh process (other BLAS thread setting, kernels loaded anew) trains the same
    network bit for bit."""
    script = ("import sys; sys.path.insert(0, sys.argv[1]); import test_training as t; "
              "curves = t.training_and_test_curves(); "
              "print(t._digest(t._network(curves), t.ideal_patterns(curves[0])))")
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"}
    other = subprocess.run([sys.executable, "-c", script, str(Path(__file__).parent)], env=env,
                           capture_output=True, text=True, check=True).stdout.split()[-1]
    assert other == _digest(_network(curves), exact_patterns)


def _stacked(layout, net, z, u, scale, free, theta, top):
    """The stacked residuals f and Jacobian A that :meth:`_Linearization.factor` reduces,
    from CasADi's virtual machine (:class:`_Residuals`, checked against finite
    differences above)."""
    r, jac = _Residuals(layout, net, z, u, scale).residual_and_jacobian(theta)
    size = int(free.sum())
    root = 1 / math.sqrt(len(u))
    return (np.concatenate([top[:size, -1], r * root]), np.vstack([top[:size, :size], jac[:, free] * root]),
            float(r @ r))


@pytest.mark.parametrize("parameterization", ["cholesky", "additive", "diagonal", "paper"])
def test_compiled_factor_matches_the_virtual_machine(curves, parameterization):
    """The compiled kernels' blockwise QR gives R^T R = A^T A, R^T Q^T f = A^T f and the
    sums of squares of the virtual machine's residuals and Jacobian (a pattern count that
    is not a multiple of the block: the padding must not count)."""
    net = _network(curves)
    joint = 0
    s = curves[0].sample(10.0 / (KERNEL_BLOCK + 187))
    z, u = features(NOMINAL, s.q, s.qd, s.qdd)[:, joint, :], NOMINAL.inverse(s.q, s.qd, s.qdd)["u"][:, joint]
    assert len(u) % KERNEL_BLOCK
    layout, scale = _layout(parameterization), net.z_max[joint]
    rng = np.random.default_rng(3)
    theta = _to_theta(net.joints[joint], layout, scale)
    theta = theta * (1 + 0.01 * rng.standard_normal(theta.size))
    free = _free_mask(parameterization, net.joints[joint], scale)
    size = int(free.sum())
    top = np.zeros((size + 1, size + 1))
    top[np.arange(size), np.arange(size)] = 1e-4 * rng.random(size)
    top[:size, -1] = 1e-6 * rng.standard_normal(size)
    linear = _Linearization(layout, net.joints[joint], z, u, scale, free)
    triangle, rss = linear.factor(theta, top)
    f, a, rss_vm = _stacked(layout, net.joints[joint], z, u, scale, free, theta, top)
    r_factor, qtf, rho = triangle[:size, :size], triangle[:size, -1], triangle[size, size]
    gram = a.T @ a
    np.testing.assert_allclose(r_factor.T @ r_factor, gram, rtol=0, atol=1e-12 * np.abs(gram).max())
    np.testing.assert_allclose(r_factor.T @ qtf, a.T @ f, rtol=0, atol=1e-12 * np.abs(a.T @ f).max())
    assert qtf @ qtf + rho * rho == pytest.approx(f @ f, rel=1e-12)
    assert rss == pytest.approx(rss_vm, rel=1e-12) and linear.value(theta) == pytest.approx(rss_vm, rel=1e-12)
    assert np.allclose(np.tril(triangle, -1), 0)


def test_compiled_gradient_and_gauss_newton_matrix_match_finite_differences(curves):
    """On a small case (40 patterns), J^T r and J^T J from the compiled factor against
    central differences of the residuals, evaluated the other way: mapped back to
    (mu, sigma, h, w) and run through eq. 16."""
    net = _network(curves)
    joint = 1
    s = curves[1].sample(0.25)
    zz = features(NOMINAL, s.q, s.qd, s.qdd)
    z, target = zz[:, joint, :], NOMINAL.inverse(s.q, s.qd, s.qdd)["u"][:, joint]
    scale = net.z_max[joint]
    rng = np.random.default_rng(11)
    theta = _to_theta(net.joints[joint], "cholesky", scale)
    theta = theta * (1 + 0.01 * rng.standard_normal(theta.size))
    free = _free_mask("cholesky", net.joints[joint], scale)
    size = int(free.sum())
    triangle, _ = _Linearization("cholesky", net.joints[joint], z, target, scale, free).factor(
        theta, np.zeros((size + 1, size + 1)))
    r_factor, qtf = triangle[:size, :size], triangle[:size, -1]
    count = len(target)

    def residuals(th):
        joints = list(net.joints)
        joints[joint] = _from_theta(th, "cholesky", net.joints[joint], scale)
        return (net.with_joints(joints).evaluate(zz)[:, joint] - target) / math.sqrt(count)

    columns = rng.choice(size, 20, replace=False)
    fd = np.empty((count, columns.size))
    for i, c in enumerate(columns):
        h = 1e-6 * max(abs(theta[c]), 1e-2)
        up, down = theta.copy(), theta.copy()
        up[c] += h
        down[c] -= h
        fd[:, i] = (residuals(up) - residuals(down)) / (2 * h)
    r = residuals(theta)
    gram = (r_factor.T @ r_factor)[np.ix_(columns, columns)]
    np.testing.assert_allclose(gram, fd.T @ fd, rtol=1e-5, atol=1e-6 * np.abs(gram).max())
    np.testing.assert_allclose((r_factor.T @ qtf)[columns], fd.T @ r, rtol=1e-5,
                               atol=1e-6 * np.abs(fd.T @ r).max())


def test_a_corrupted_or_unloadable_kernel_is_rebuilt(tmp_path):
    """A cached library whose bytes no longer match its manifest, or that matches but does
    not load, is compiled again and gives the right values (fresh processes: a process
    does not load a library path twice)."""
    script = ("import casadi as ca; from pycontrol.kernels import compiled; x = ca.SX.sym('x'); "
              "f = compiled([ca.Function('pc_test_twice_sin', [x], [2 * ca.sin(x)])], "
              "stem='pc_test')['pc_test_twice_sin']; print(repr(float(f(0.5))))")
    env = {**os.environ, "PYCONTROL_CACHE": str(tmp_path)}

    def run():
        return float(subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True,
                                    check=True).stdout.split()[-1])

    assert run() == 2 * math.sin(0.5)
    [library] = (tmp_path / "kernels").glob("*.so")
    manifest = library.with_suffix(".json")

    def intact():
        meta = json.loads(manifest.read_text())
        return meta["sha256"] == hashlib.sha256(library.read_bytes()).hexdigest()

    altered = bytearray(library.read_bytes())
    altered[len(altered) // 2:len(altered) // 2 + 64] = b"\xff" * 64
    library.write_bytes(bytes(altered))
    assert not intact()
    assert run() == 2 * math.sin(0.5)
    assert intact() and library.read_bytes() != bytes(altered)

    junk = b"not a shared library"
    library.write_bytes(junk)
    meta = json.loads(manifest.read_text())
    manifest.write_text(json.dumps({**meta, "size": len(junk), "sha256": hashlib.sha256(junk).hexdigest()}))
    assert run() == 2 * math.sin(0.5)
    assert intact() and library.read_bytes() != junk


def test_backprop_follows_the_paper_and_is_seeded(curves, exact_patterns):
    """Per-pattern descent at the paper's rate lowers the error, reproducibly for a seed."""
    net = _network(curves)
    runs = [fit(net, exact_patterns, method="backprop", max_iterations=3, seed=4) for _ in range(2)]
    for j in runs[0].joints:
        assert j.rms_final < j.rms_initial and j.iterations == 3
    np.testing.assert_array_equal(runs[0].network.joints[0].theta(), runs[1].network.joints[0].theta())
    other = fit(net, exact_patterns, method="backprop", max_iterations=3, seed=5)
    assert not np.array_equal(other.network.joints[0].theta(), runs[0].network.joints[0].theta())


def test_diverging_backprop_is_an_error(curves, exact_patterns):
    with pytest.raises(TrainingError, match="backpropagation diverged at epoch 1"):
        fit(_network(curves), exact_patterns, method="backprop", rate=1e4, max_iterations=5)


def test_nan_in_patterns_is_an_error(exact_patterns):
    qdd = np.array(exact_patterns.qdd)
    qdd[17, 1] = np.nan
    with pytest.raises(TrainingError, match=r"qdd has 1 non-finite value\(s\), first at index \[17, 1\]"):
        TeachingPatterns(t=exact_patterns.t, q=exact_patterns.q, qd=exact_patterns.qd, qdd=qdd,
                         u=exact_patterns.u, source="test")


def test_too_few_patterns_is_an_error(curves, exact_patterns):
    few = TeachingPatterns(*(getattr(exact_patterns, k)[:100] for k in ("t", "q", "qd", "qdd", "u")))
    with pytest.raises(TrainingError, match=r"joint 1: 100 teaching pattern\(s\) \(unsaturated\) for 210 "
                                            r"parameters; need at least 420"):
        fit(_network(curves), few)


def test_saturated_samples_are_not_patterns():
    class Result:
        t = np.arange(3.0)
        q = qd = qdd = u = np.zeros((3, 2))
        tau = np.array([[0.1, 1.0], [2.0, 0.5], [0.0, -1.0]])
        source = "fake"

    p = TeachingPatterns.from_plant(Result(), tau_max=(2.0, 1.0))
    np.testing.assert_array_equal(p.valid, [[True, False], [False, True], [True, False]])


def test_bad_options_are_named(curves, exact_patterns):
    net = _network(curves)
    with pytest.raises(TrainingError, match="parameterization must be one of"):
        fit(net, exact_patterns, parameterization="full")
    with pytest.raises(TrainingError, match="backpropagation updates the paper's own parameters"):
        fit(net, exact_patterns, method="backprop", parameterization="cholesky")
    with pytest.raises(TrainingError, match="rounds = 0"):
        learn(net, curves[0], rounds=0)


def test_trained_network_generalizes_on_the_plant(curves, fmu):
    """Issue 4: trained on the plant along the training curve, the GNN-FC tracks the circle
    (which it never saw) far better than the untrained one and within a tenth of the
    paper's E_fc (case 1 friction)."""
    from pycontrol.control import controllers as ctl
    from pycontrol.control.drive import drive
    from pycontrol.control.metrics import run_metrics

    friction = {"D1": 0.008, "D2": 0.008, "mu1": 0.0008, "mu2": 0.0008}
    net = _network(curves)
    learned = learn(net, curves[0], params=friction, fmu=fmu, max_patterns=1000)
    scores = {}
    for name, n in (("untrained", net), ("trained", learned.network)):
        run = drive(ctl.GnnController(n), curves[1], params=friction, fmu=fmu)
        scores[name] = run_metrics(run, tau_max=(2.0, 1.0), path=curves[1].path).e_rms_cart_mm
    assert scores["trained"] < 0.1 * 0.0211
    assert scores["trained"] < 1e-3 * scores["untrained"]
