"""The nominal inverse dynamics (pycontrol.model.dynamics, CasADi) against the Modelica plant's
forward dynamics: two independent definitions of eqs. 3-6 / 12-15 must invert each other."""

import numpy as np
import pytest

from pycontrol.model.dynamics import NominalModel, ParameterError
from pycontrol.plant.modelica import load_model


def test_inverse_dynamics_inverts_the_plant():
    plant = load_model()
    nominal = NominalModel(sign_smoothing=1e-3)  # the plant's tanh(qd / v_fric)
    pv = plant.parameter_vector({"tau_max1": 1e9, "tau_max2": 1e9})  # no saturation here
    rng = np.random.default_rng(2)
    q = rng.uniform(-2, 2, (40, 2))
    qd = rng.uniform(-1, 1, (40, 2))
    qdd = rng.uniform(-5, 5, (40, 2))
    u = nominal.inverse(q, qd, qdd)["u"]
    for k in range(40):
        xdot = np.asarray(plant.ode(np.r_[q[k], qd[k]], u[k], pv)).ravel()
        np.testing.assert_allclose(xdot[2:], qdd[k], rtol=1e-10, atol=1e-10)


def test_features_match_eq_17_18_coefficients():
    """Eqs. 17-18 print the paper's interference coefficients 0.115 and 0.058."""
    nominal = NominalModel()
    q, qd, qdd = [[0.0, 0.0]], [[0.0, 0.0]], [[1.0, 0.0]]
    i = nominal.inverse(q, qd, qdd)["interference"][0]
    assert i[0] == pytest.approx(0.115, abs=5e-4)          # 0.115 cos(q2) qdd1
    assert i[1] == pytest.approx(0.058 + 0.058, abs=1e-3)  # (0.058 + 0.058 cos q2) qdd1


def test_sign_is_exact_by_default():
    f = NominalModel().inverse([[0, 0]], [[1e-9, -1e-9]], [[0, 0]])["friction"][0]
    assert f[0] == pytest.approx(0.0008, rel=1e-4) and f[1] == pytest.approx(-0.0008, rel=1e-4)


def test_mass_matrix_is_symmetric_positive_definite():
    m = NominalModel().mass_matrix([0.3, 1.1])
    np.testing.assert_allclose(m, m.T)
    assert np.all(np.linalg.eigvalsh(m) > 0)


@pytest.mark.parametrize("bad, message", [({"m2": -1.0}, "m2 = -1.0: must be > 0"),
                                          ({"Kp1": 0.0}, "Kp1 = 0.0: must be > 0"),
                                          ({"D1": float("nan")}, "D1 = nan: expected a finite"),
                                          ({"mass": 1.0}, "parameters.mass: unknown parameter")])
def test_bad_parameters_are_named(bad, message):
    with pytest.raises(ParameterError, match=message):
        NominalModel(bad)
