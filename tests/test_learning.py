"""Learning that holds up off its training curve (issue 10): the gated residual network
against an independent inverse of the plant (tests/arm_oracle.py), its envelope and gate,
ILC's update against a dense solve, and range checks before training."""

import numpy as np
import scipy.linalg
import pytest

import arm_oracle
from pycontrol.control.controllers import GatedResidualGnn, NominalInverse
from pycontrol.learning.envelope import Envelope
from pycontrol.learning.patterns import TeachingPatterns
from pycontrol.learning.network import FEATURES, features
from pycontrol.learning.residual import fit_residual
from pycontrol.model.dynamics import NominalModel
from pycontrol.motion.paths import Circle, TrainingCurve
from pycontrol.motion.trajectory import fixed_period

CENTRE = (0.28, 0.12)
MODEL = NominalModel({"D1": 8.0, "D2": 8.0, "mu1": 0.32, "mu2": 0.32}, sign_smoothing=1e-3)
#: A plant the model gets wrong: heavier link 2 further out, other motor inertias, weaker
#: motors, more friction and a Stribeck excess the model lacks.
PLANT = arm_oracle.params(m2=2.4, lg2=0.12, JM1=5e-7, Kt1=0.0936, Kt2=0.0549, D1=12.0, D2=12.0, mu1=0.48,
                          mu2=0.48, mu_s1=0.24, mu_s2=0.24, v_st=0.02)


def oracle_inverse(p, q, qd, qdd) -> np.ndarray:
    """The plant's command for a motion (N, 2) from eqs. 3-6 solved for u (unsaturated
    servo: tau = Kt Kv (Kp (u - q) - qd)), NumPy, independent of pycontrol."""
    out = np.empty_like(q)
    for k in range(len(q)):
        a = p["m2"] * p["l1"] * p["lg2"]
        s2 = np.sin(q[k, 1])
        velocity = np.array([-2 * a * qd[k, 0] * qd[k, 1] * s2 - a * qd[k, 1] ** 2 * s2, a * qd[k, 0] ** 2 * s2])
        tau = arm_oracle.mass_matrix(p, q[k]) @ qdd[k] + velocity + arm_oracle.friction(p, qd[k])
        for j in (1, 2):
            out[k, j - 1] = q[k, j - 1] + (tau[j - 1] / (p[f"Kt{j}"] * p[f"Kv{j}"]) + qd[k, j - 1]) / p[f"Kp{j}"]
    return out


def patterns_along(traj, dt=1e-3) -> TeachingPatterns:
    s = traj.sample(dt)
    return TeachingPatterns(t=s.t, q=s.q, qd=s.qd, qdd=s.qdd, u=oracle_inverse(PLANT, s.q, s.qd, s.qdd))


#: Training motions covering a region (as scenarios/data/region_plan.toml's curves).
MOTIONS = [fixed_period(TrainingCurve(CENTRE, 0.02, harmonic=2), period=10.0),
           fixed_period(TrainingCurve((0.30, 0.15), 0.03, harmonic=3), period=8.0),
           fixed_period(Circle((0.29, 0.14), 0.04), period=6.0)]


@pytest.fixture(scope="module")
def trained():
    patterns = patterns_along(MOTIONS[0])
    for motion in MOTIONS[1:]:
        patterns = patterns.concatenate(patterns_along(motion))
    return fit_residual(MODEL, patterns)


@pytest.mark.parametrize("circle", [(CENTRE, 0.02, 10.0), ((0.29, 0.13), 0.025, 8.0)], ids=["table1", "between"])
def test_the_correction_recovers_the_plant_inverse_on_a_motion_it_never_saw(trained, circle):
    network, record = trained
    centre, radius, period = circle
    test = fixed_period(Circle(centre, radius), period=period).sample(1e-3)
    truth = oracle_inverse(PLANT, test.q, test.qd, test.qdd)
    nominal = NominalInverse(MODEL).continuous(test.q, test.qd, test.qdd)
    learned = GatedResidualGnn(network).continuous(test.q, test.qd, test.qdd)
    assert network.envelope.coverage(network.features(test.q, test.qd, test.qdd)).inside == 1.0
    before, after = (np.sqrt(np.mean((u - truth) ** 2, axis=0)) for u in (nominal, learned))
    print(f"RMS |u - u_plant| on the circle [rad]: nominal {before}, learned {after}; fit {record['joints']}")
    assert np.all(before > 1e-3)  # the model is wrong by a milliradian
    assert np.all(after < 3e-3 * before)


def test_far_outside_the_envelope_the_command_is_the_nominal_inverse(trained):
    """Where a joint's inputs lie beyond margin + 6 fade of the envelope (the gate below
    exp(-18) = 1.5e-8), its command is the nominal inverse's within 1e-10 rad."""
    network, _ = trained
    far = fixed_period(Circle((0.20, 0.27), 0.03), period=6.0).sample(1e-3)
    distance = network.envelope.distance(network.features(far.q, far.qd, far.qdd)).max(axis=2)  # (N, 2)
    beyond = distance > network.margin + 6 * network.fade
    assert network.envelope.coverage(network.features(far.q, far.qd, far.qdd)).inside == 0.0
    assert beyond.mean() > 0.3
    learned = GatedResidualGnn(network).continuous(far.q, far.qd, far.qdd)
    nominal = NominalInverse(MODEL).continuous(far.q, far.qd, far.qdd)
    assert np.abs(learned - nominal)[beyond].max() <= 1e-10


@pytest.mark.parametrize("joint", [0, 1], ids=["q1", "q2"])
def test_the_gate_holds_within_the_margin_and_fades_beyond_for_both_joints(trained, joint):
    """A training sample moved in one joint's angle only (its other inputs stay where they
    were): the gate of both joints' corrections, from the network's CasADi function, is
    exp(-(max(d - margin, 0) / fade)^2 / 2) of the distance d beyond the range (the plane's
    distance, the other angle in range). A gate that ignored the other joint would keep
    the other joint's correction at 1."""
    network, _ = trained
    env = network.envelope
    sample = MOTIONS[0].sample(1e-3)
    k = int(np.argmax(sample.q[:, joint]))  # the sample at the top of this angle's range
    excess = np.array([0.0, 0.3 * network.margin, network.margin, network.margin + network.fade,
                       network.margin + 5 * network.fade])
    q = np.repeat(sample.q[k:k + 1], len(excess), axis=0)
    q[:, joint] = env.hi[joint, 0] + excess * env.half_range()[joint, 0]
    qd, qdd = (np.repeat(a[k:k + 1], len(excess), axis=0) for a in (sample.qd, sample.qdd))
    z = network.features(q, qd, qdd)
    distance = env.distance(z)
    np.testing.assert_allclose(distance[:, joint, 0], excess, atol=1e-12)
    np.testing.assert_allclose(env.plane_distance(z), excess, atol=1e-12)
    gate = network.evaluate(q, qd, qdd)["gate"]
    expected = np.exp(-0.5 * (np.maximum(excess - network.margin, 0) / network.fade) ** 2)
    for j in range(2):
        np.testing.assert_allclose(gate[:, j], expected, rtol=1e-12, atol=1e-300)


def test_a_pair_of_angles_never_visited_together_is_outside_though_each_angle_was_seen():
    """Two motions, one with both angles low, one with both high (hand-made inputs): each
    angle alone covers its whole range, so per input every sample is inside; the pair
    (low, high) is in no visited cell of the joint-angle plane. By hand: scaled angles
    x = 2 z - 1, cells 0.25 wide; the low motion visits the diagonal cells 0 to 2 (z = 0.25
    is cell 2's edge), the high one 6 and 7; the probe (-0.8, 0.8) lies max(0.3, 1.05) from
    cell (2, 2), the nearest (cell (6, 6): max(1.3, 0.05))."""
    t = np.arange(40) * 1e-3
    t[20:] += 1.0  # two motions
    z = np.empty((40, 2, 5))
    z[:, :, 1:] = np.linspace(0.0, 1.0, 40)[:, None, None]  # the other inputs cover their ranges
    ramp = np.linspace(0.0, 0.25, 20)
    z[:20, :, 0] = ramp[:, None]  # both angles low ...
    z[20:, :, 0] = 0.75 + ramp[:, None]  # ... then both high
    env = Envelope.of(z, FEATURES, t=t, cells=4, plane_cells=8)
    probe = np.full((2, 2, 5), 0.5)
    probe[:, 0, 0], probe[:, 1, 0] = [0.1, 0.1], [0.1, 0.9]  # (low, low) visited; (low, high) never
    assert np.all(env.distance(probe) == 0)  # each angle alone was seen
    np.testing.assert_allclose(env.plane_distance(probe), [0.0, 1.05], atol=1e-12)
    assert env.coverage(probe).inside == 0.5 and "pair of the joints' angles" in env.coverage(probe).worst


def test_the_envelope_counts_the_cells_a_motion_passes_between_samples():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    z = np.zeros((4, 2, 5))
    z[:, :, :] = np.arange(5)[None, None, :] * 0.1  # constant but for the first input
    z[:, :, 1:] += np.array([0.0, 1.0, 2.0, 3.0])[:, None, None] * 1e-3
    z[:, :, 0] = np.array([0.0, 1.0, 0.9, 0.95])[:, None]  # jumps from 0 to 1 between samples 0 and 1
    joined = Envelope.of(z, FEATURES, t=t, cells=10)
    apart = Envelope.of(z, FEATURES, cells=10)
    assert joined.support[0, 0].all()
    assert apart.support[0, 0].tolist() == [True] + [False] * 8 + [True]
    assert apart.coverage(np.full((1, 2, 5), 0.5) * np.array([1, 1e-3, 1e-3, 1e-3, 1e-3])).inside == 0.0


def test_ilc_update_is_the_norm_optimal_step():
    """The update against the dense solve of (G^T G + w I) du = G^T e, G built from the
    impulse response of the joint's servo filter; at the default weight over 2000 holds,
    where conjugate gradients stopped 1e-3 off."""
    from scipy.signal import lfilter

    from pycontrol.control.ilc import DEFAULT_WEIGHT, servo_filter, update

    filters = [servo_filter(MODEL, j, 1e-3) for j in range(2)]
    rng = np.random.default_rng(3)
    for n, weight in ((400, 1e-4), (2000, DEFAULT_WEIGHT)):
        error = rng.normal(size=(n, 2)) * 1e-4
        du = update(error, filters, weight=weight)
        for j, (b, a) in enumerate(filters):
            g = scipy.linalg.toeplitz(lfilter(b, a, np.eye(n)[0]), np.zeros(n))
            dense = np.linalg.solve(g.T @ g + weight * np.eye(n), g.T @ error[:, j])
            assert np.abs(du[:, j] - dense).max() <= 1e-8 * np.abs(dense).max(), (n, j)


def test_the_corrections_held_out_decision_judges_the_model_identified_without_the_held_out_motion():
    """Both candidates of the correction's decision come from the training part: the base
    it is judged against is the model identified without the held-out motion (stub
    identifications: that part gives the plant's parameters with link 2's mass 5 % off;
    all the data gives them exactly). Oracle: that model's command error on the held-out
    motion, computed here. Judging the base identified on all the data (the held-out motion
    included) would give the exact model's smaller error instead."""
    from types import SimpleNamespace

    from pycontrol.learning.grounded import command_error, fit_grounded, split_holdout

    patterns = patterns_along(MOTIONS[0])
    for motion in MOTIONS[1:]:
        patterns = patterns.concatenate(patterns_along(motion))
    exact = {k: PLANT[k] for k in MODEL.parameters}
    parts = {"training": NominalModel({**exact, "m2": 1.05 * PLANT["m2"]}, sign_smoothing=MODEL.sign_smoothing),
             "all": NominalModel(exact, sign_smoothing=MODEL.sign_smoothing)}

    def identify_part(part, metadata=None):
        return SimpleNamespace(model=parts[part], method="stub", held={}, base=(), to_dict=lambda: {})

    _, record = fit_grounded(MODEL, patterns, motions=len(MOTIONS), units=8, identify_part=identify_part)
    _, held = split_holdout(patterns, len(MOTIONS))
    expected = command_error(parts["training"].inverse(held.q, held.qd, held.qdd)["u"], held)
    exact_error = command_error(parts["all"].inverse(held.q, held.qd, held.qdd)["u"], held)
    assert record["identification"]["chosen"]
    assert record["correction"]["held_out_error"]["model"] == pytest.approx(expected, rel=1e-12)
    assert expected > 2 * exact_error
    # the margin: each candidate's held-out error is that of the correction fitted on the
    # training part with that margin (recomputed here), and the chosen one the smallest
    from pycontrol.learning.grounded import MARGINS, _network_command
    from pycontrol.learning.residual import fit_residual

    train, _ = split_holdout(patterns, len(MOTIONS))
    by_margin = record["correction"]["held_out_error"]["by_margin"]
    for margin in MARGINS:
        net, _ = fit_residual(parts["training"], train, units=8, margin=margin)
        assert by_margin[str(margin)] == pytest.approx(command_error(_network_command(net, held), held), rel=1e-12)
    assert by_margin[str(record["correction"]["margin"])] == min(by_margin.values())
