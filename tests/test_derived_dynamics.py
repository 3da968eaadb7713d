"""The controllers' model is derived from the Modelica source (pycontrol.model.dynamics):
against the hand-written eq. 12 (tests/arm_oracle.py) and on a Stribeck plant (a modified
copy of the package, whose FMU and controllers must change together: tests/test_own_arm.py)."""

import tomllib

import numpy as np
import pytest

import arm_oracle
from pycontrol.model.dynamics import PARAMETER_NAMES, NominalModel, ParameterError, derive
from pycontrol.resources import scenario_file

STRIBECK = {"m2": 2.628, "Kt1": 0.0936, "mu1": 0.48, "mu2": 0.3, "mu_s1": 0.24, "mu_s2": 0.1, "v_st": 0.02,
            "D1": 12.0, "JM2": 3.1e-7, "lg2": 0.11}


@pytest.mark.parametrize("exact_sign", [False, True])
def test_derived_inverse_equals_the_hand_written_oracle(exact_sign):
    """Oracle: eq. 12 written out by hand with the Stribeck friction (arm_oracle.inverse).
    Both are exact formulas of the same equations: they agree to rounding (1e-12 relative)."""
    p = arm_oracle.params(**STRIBECK)
    model = NominalModel({k: v for k, v in p.items() if k not in ("v_fric", "tau_max1", "tau_max2")},
                         sign_smoothing=0.0 if exact_sign else p["v_fric"])
    rng = np.random.default_rng(7)
    q, qd, qdd = rng.uniform(-2, 2, (60, 2)), rng.uniform(-1, 1, (60, 2)), rng.uniform(-5, 5, (60, 2))
    qd[:5] *= 1e-3  # inside the Stribeck and tanh regions
    got = model.inverse(q, qd, qdd)
    for k in range(len(q)):
        want = arm_oracle.inverse(p, q[k], qd[k], qdd[k], exact_sign=exact_sign)
        for name, value in want.items():
            np.testing.assert_allclose(got[name][k], value, rtol=1e-12, atol=0, err_msg=name)
    np.testing.assert_allclose(model.mass_matrix(q[0]), arm_oracle.mass_matrix(p, q[0]), rtol=1e-12)


def test_parameters_come_from_the_modelica_declarations():
    dynamics = derive()
    declared = {v.name: v for v in dynamics.parameters}
    assert {"mu_s1", "mu_s2", "v_st"} <= set(PARAMETER_NAMES)
    assert "tau_max1" not in PARAMETER_NAMES  # the inverse is the one below saturation
    assert declared["m2"].unit == "kg" and declared["m2"].positive and declared["D1"].min == 0
    with pytest.raises(ParameterError) as err:
        NominalModel({"m2": -1.0, "mu_1": 0.1, "v_fric": 1e-3})
    message = str(err.value)
    assert "m2 = -1.0: must be > 0" in message and "did you mean 'mu1'" in message
    assert "v_fric: the model's Coulomb regularization is its sign_smoothing" in message


def test_the_nominal_inverse_with_the_exact_parameters_tracks_a_stribeck_plant():
    """mismatch.toml's actual arm (Stribeck excess 0.24 N.m) given as the nominal model: the
    exact inverse reaches the hold floor (<= 1e-5 mm); the paper's model without Stribeck
    terms (the file's own nominal) is far off."""
    import pycontrol
    from pycontrol.experiment.scenario import parse

    path = scenario_file("mismatch")
    document = tomllib.loads(path.read_text())
    document["nominal"] = {"base": "plant"}
    document["controllers"] = {"compare": ["nominal"]}
    document.pop("training")
    result = pycontrol.run(parse(document, source=str(path), base_dir=path.parent), cache=None)
    error = result.e_rms_cart_mm("nominal")
    print(f"mismatch plant as its own nominal: E_rms {error:.3g} mm")
    assert error <= 1e-5


def test_the_derived_model_is_cached_by_content(tmp_path):
    """A second process finds the derived model on disk: it does not import pymoca, and
    its functions give the same values as a fresh derivation, bit for bit."""
    import subprocess
    import sys

    from pycontrol.model import dynamics

    script = ("import sys, numpy as np; from pycontrol.model.dynamics import NominalModel; "
              "print(repr(NominalModel(sign_smoothing=1e-3).inverse([[0.1, 0.2]], [[0.3, -0.2]], [[1.0, 2.0]])"
              "['u'].tolist())); print('pymoca' in sys.modules)")
    env = {**__import__("os").environ, "PYCONTROL_CACHE": str(tmp_path)}
    runs = [subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
            for _ in range(2)]
    assert [r.stdout.split("\n")[1] for r in runs] == ["True", "False"]  # derived once, then read
    fresh = dynamics._derive(None).smooth([0.1, 0.2], [0.3, -0.2], [1.0, 2.0], NominalModel().p, 1e-3)[0]
    assert runs[0].stdout.split("\n")[0] == runs[1].stdout.split("\n")[0] == repr([np.asarray(fresh).ravel().tolist()])
