"""The explicit ODE pymoca + pycontrol.modelica make of the Modelica source, against an
independent NumPy implementation of eqs. 3-7 (tests/arm_oracle.py)."""

import numpy as np
import pytest

import arm_oracle
from pycontrol.errors import ModelError
from pycontrol.modelica import load_model


@pytest.fixture(scope="module")
def model():
    return load_model()


def test_boundary_matches_the_fmu_contract(model):
    assert [v.name for v in model.inputs] == ["u1", "u2"]
    assert [v.name for v in model.outputs] == ["q1", "q2", "qd1", "qd2", "qdd1", "qdd2",
                                               "tau1", "tau2", "x", "y"]
    names = {v.name for v in model.parameters}
    contract = set("Kp1 Kp2 Kv1 Kv2 Kt1 Kt2 k1 k2 JM1 JM2 m1 m2 l1 l2 lg1 lg2 D1 D2 mu1 mu2 "
                   "tau_max1 tau_max2 v_fric q1_0 q2_0 qd1_0 qd2_0".split())
    assert contract <= names
    for v in (*model.parameters, *model.inputs, *model.outputs):
        assert v.description and v.description != v.name, v.name
    units = {v.name: v.unit for v in (*model.parameters, *model.inputs, *model.outputs)}
    assert units["u1"] == "rad" and units["qd2"] == "rad/s" and units["qdd1"] == "rad/s2"
    assert units["tau1"] == "N.m" and units["x"] == "m" and units["Kt1"] == "N.m.s2/rad"
    assert units["m1"] == "kg" and units["JM2"] == "kg.m2" and units["D1"] == "N.m.s/rad"


def test_defaults_are_the_papers(model):
    d = model.parameter_defaults
    for key, value in arm_oracle.PAPER.items():
        assert d[key] == pytest.approx(value), key


@pytest.mark.parametrize("overrides", [{}, {"D1": 8.0, "D2": 8.0, "mu1": 0.32, "mu2": 0.32},
                                       {"m1": 3.5, "m2": 1.5, "mu_s1": 0.2, "mu_s2": 0.1}])
def test_ode_matches_numpy_oracle_at_random_points(model, overrides):
    rng = np.random.default_rng(1)
    p = arm_oracle.params(**overrides)
    pv = model.parameter_vector(overrides)
    for _ in range(50):
        q = rng.uniform(-2, 2, 2)
        qd = rng.uniform(-1, 1, 2) * rng.choice([1e-4, 1e-2, 1])
        u = q + rng.uniform(-1, 1, 2) * rng.choice([1e-4, 1e-2])  # in and out of saturation
        xdot = np.asarray(model.ode(np.r_[q, qd], u, pv)).ravel()
        np.testing.assert_allclose(xdot[:2], qd, rtol=0, atol=0)
        np.testing.assert_allclose(xdot[2:], arm_oracle.accelerations(p, q, qd, u), rtol=1e-12, atol=1e-12)
        y = np.asarray(model.out(np.r_[q, qd], u, pv)).ravel()
        np.testing.assert_allclose(y[6:8], arm_oracle.torque(p, q, qd, u), rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(y[8:10], arm_oracle.tool_point(p, q), rtol=1e-14)


def test_initial_states_come_from_parameters(model):
    pv = model.parameter_vector({"q1_0": 0.3, "q2_0": -1.2, "qd1_0": 0.01, "qd2_0": -0.02})
    np.testing.assert_allclose(np.asarray(model.init(pv)).ravel(), [0.3, -1.2, 0.01, -0.02])


def test_unknown_parameter_is_refused(model):
    with pytest.raises(ModelError, match="unknown parameter 'mass1'"):
        model.parameter_vector({"mass1": 1.0})


def test_missing_model_is_a_clear_error(tmp_path):
    with pytest.raises(ModelError, match="no Modelica files"):
        load_model(str(tmp_path), "ContourArm.ServoArm")
