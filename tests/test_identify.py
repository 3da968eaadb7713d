"""Identification of the arm's parameters (pycontrol.learning.identify) on FMU data, on a
noisy log made from the FMU, and on data that cannot determine everything; the gnn built on
it (pycontrol.learning.grounded). Oracles: the plant's true parameters (the FMU's), finite
differences, the nominal inverse's own run."""

import numpy as np
import pytest

from pycontrol.control import controllers as ctl
from pycontrol.control.drive import drive
from pycontrol.control.metrics import run_metrics
from pycontrol.control.teaching import collect_patterns
from pycontrol.learning.grounded import command_error, fit_grounded
from pycontrol.learning.identify import coefficients, identify, scaled_jacobian
from pycontrol.learning.patterns import TeachingPatterns
from pycontrol.model.dynamics import NominalModel
from pycontrol.motion.paths import Circle
from pycontrol.motion.trajectory import fixed_period

#: mismatch.toml's actual arm: masses, torque constants, friction 1.5x, a Stribeck excess
PLANT_A = {"m2": 2.628, "Kt1": 0.0936, "Kt2": 0.0549, "D1": 12.0, "D2": 12.0, "mu1": 0.48, "mu2": 0.48,
           "mu_s1": 0.24, "mu_s2": 0.24, "v_st": 0.02}
LIMITS = {"tau_max1": 3.0, "tau_max2": 3.0}
NOMINAL = NominalModel({"D1": 8.0, "D2": 8.0, "mu1": 0.32, "mu2": 0.32}, sign_smoothing=1e-3)
#: a motion no training motion comes near: the held-out check
ELSEWHERE = fixed_period(Circle((0.20, 0.26), 0.03), period=3.0)


def _true(model=NOMINAL):
    return NominalModel({**model.parameters, **PLANT_A}, sign_smoothing=model.sign_smoothing)


@pytest.fixture(scope="module")
def designed_patterns(fmu, cache, tmp_path_factory):
    """Plant A's teaching patterns along a plan from `pycontrol plan` (the region around
    (0.29, 0.14) m, designed with plant A's nominal model and torque limits; one start)."""
    from pycontrol.cli import main
    from pycontrol.experiment.plans import plan_trajectories, read_plan
    from pycontrol.experiment.scenario import Limits

    folder = tmp_path_factory.mktemp("designed")
    (folder / "model.toml").write_text(
        'path = { kind = "circle", centre = [0.29, 0.14], radius = 0.02 }\n'
        'timing = { law = "fixed_period", period = 6.0 }\nlimits = { tau_max = [3.0, 3.0] }\n'
        '[controllers]\ncompare = ["nominal"]\n'
        '[nominal]\nbase = "paper"\nparameters = { D1 = 8.0, D2 = 8.0, mu1 = 0.32, mu2 = 0.32 }\n')
    assert main(["plan", "--region", "0.29,0.14,0.08", "--tau-max", "3,3", "--starts", "1", "--nominal",
                 str(folder / "model.toml"), "--out", str(folder / "plan.toml"), "--cache", str(cache.root)]) == 0
    motions = plan_trajectories(read_plan(folder / "plan.toml"), base_dir=folder, model=NOMINAL,
                                limits=Limits(tau_max=[3.0, 3.0]))
    patterns = None
    for i, trajectory in enumerate(motions):
        part = collect_patterns(ctl.NominalInverse(NOMINAL), trajectory, params={**PLANT_A, **LIMITS}, fmu=fmu,
                                source=f"motion {i}")
        patterns = part if patterns is None else patterns.concatenate(part)
    return patterns


def test_the_jacobian_is_the_commands_derivative():
    """Oracle: central finite differences of the model's command in each parameter."""
    rng = np.random.default_rng(4)
    q, qd, qdd = rng.uniform(0.2, 1.5, (5, 2)), rng.uniform(-0.5, 0.5, (5, 2)), rng.uniform(-2, 2, (5, 2))
    model = _true()
    names, jac = scaled_jacobian(model, q, qd, qdd)
    u = model.inverse(q, qd, qdd)["u"]
    weights = 1 / np.sqrt(np.mean((u - q) ** 2, axis=0))
    for k, name in enumerate(names):
        h = 1e-6
        up = NominalModel({**model.parameters, name: model.parameters[name] * np.exp(h)}, sign_smoothing=1e-3)
        down = NominalModel({**model.parameters, name: model.parameters[name] * np.exp(-h)}, sign_smoothing=1e-3)
        fd = (up.inverse(q, qd, qdd)["u"] - down.inverse(q, qd, qdd)["u"]) / (2 * h) * weights
        # the difference's rounding, eps |u| / h per unit weight (its truncation, h^2 u''' / 6, is far below)
        rounding = 10 * np.finfo(float).eps * np.abs(u).max() * weights.max() / h
        np.testing.assert_allclose(jac[:, k], fd.ravel(), rtol=1e-6, atol=rounding, err_msg=name)


@pytest.mark.xdist_group("design A")
def test_a_stribeck_plant_is_identified_from_fmu_data_of_a_designed_plan(designed_patterns, fmu):
    """Every coefficient the data determine is within 1 % of the one the plant's true
    parameters give; the identified model's command error on a motion it never saw is at
    most 1/20 of the nominal model's."""
    patterns = designed_patterns
    result = identify(NOMINAL, patterns)
    true = coefficients(_true())
    got = result.coefficients()
    assert len(result.determined) >= 12, result.determined
    for name in result.determined:
        assert got[name] == pytest.approx(true[name], rel=0.01), name
    held_out = collect_patterns(ctl.NominalInverse(NOMINAL), ELSEWHERE, params={**PLANT_A, **LIMITS}, fmu=fmu)
    errors = {name: command_error(m.inverse(held_out.q, held_out.qd, held_out.qdd)["u"], held_out)
              for name, m in (("nominal", NOMINAL), ("identified", result.model))}
    print(f"held-out command error: {errors}; held: {sorted(result.held)}")
    assert errors["identified"] <= errors["nominal"] / 20


def test_a_parameter_the_data_cannot_determine_is_named_with_the_motion_it_lacks():
    """Patterns of a motion whose elbow never moves (q2 fixed: an arc about the base), made
    by the true model itself: joint 2's friction cannot be identified, and the reason says
    joint 2 never reverses. The identification still runs and fits joint 1."""
    t = np.arange(0, 4, 1e-3)
    q = np.column_stack([0.5 + 0.3 * np.sin(2 * np.pi * t / 2), np.full_like(t, 1.4)])
    qd = np.column_stack([0.3 * np.pi * np.cos(2 * np.pi * t / 2), np.zeros_like(t)])
    qdd = np.column_stack([-0.3 * np.pi ** 2 * np.sin(2 * np.pi * t / 2), np.zeros_like(t)])
    u = _true().inverse(q, qd, qdd)["u"]
    result = identify(NOMINAL, TeachingPatterns(t, q, qd, qdd, u, source="elbow fixed"))
    assert "mu_s2" in result.held and "joint 2 reverses its velocity 0 time(s)" in result.held["mu_s2"]
    assert "static1" in result.determined and "static2" not in result.determined
    assert result.residual_rms["after"][0] < 1e-3 * result.residual_rms["before"][0]


def test_a_noisy_log_identifies_within_5_percent_and_gnn_beats_nominal(fmu, tmp_path):
    """A log made from the FMU (plant A along three circles; its motor torques logged, so
    the saturated samples are marked) with encoder steps of 1e-6 rad plus white noise of
    1e-6 rad on the angles: the determined coefficients within 5 % of
    the true ones, and gnn fitted from the log at least 10x better than the nominal
    inverse on a circle inside its coverage."""
    from pycontrol.learning.logs import read_log

    rng = np.random.default_rng(11)
    motions = [fixed_period(Circle((0.27, 0.14), 0.03), period=8.0), fixed_period(Circle((0.30, 0.12), 0.02), period=6.0),
               fixed_period(Circle((0.28, 0.16), 0.025), period=7.0)]
    patterns = None
    for i, motion in enumerate(motions):
        run = drive(ctl.NominalInverse(NOMINAL), motion, params={**PLANT_A, **LIMITS}, fmu=fmu)
        r = run.result
        q = np.round(r.q / 1e-6) * 1e-6 + rng.normal(scale=1e-6, size=r.q.shape)
        path = tmp_path / f"log{i}.csv"
        np.savetxt(path, np.column_stack([r.t, r.u, q, r.tau]), delimiter=",", comments="", fmt="%.17g",
                   header="t[s],u1[rad],u2[rad],q1[rad],q2[rad],tau1[N.m],tau2[N.m]")
        part = read_log(path, tau_max=(3.0, 3.0))
        patterns = part if patterns is None else patterns.concatenate(part)
    result = identify(NOMINAL, patterns)
    true, got = coefficients(_true()), result.coefficients()
    # slow circles: the friction is what these data determine (the inertias need accelerations)
    assert {"coulomb1", "coulomb2", "static1", "static2"} <= set(result.determined), result.determined
    for name in result.determined:
        assert got[name] == pytest.approx(true[name], rel=0.05), name
    network, record = fit_grounded(NOMINAL, patterns, motions=len(motions), units=20)
    inside = fixed_period(Circle((0.28, 0.14), 0.025), period=7.5)
    errors = {}
    for name, controller in (("nominal", ctl.NominalInverse(NOMINAL)), ("gnn", ctl.GatedResidualGnn(network))):
        errors[name] = run_metrics(drive(controller, inside, params={**PLANT_A, **LIMITS}, fmu=fmu),
                                   tau_max=(3.0, 3.0)).e_rms_cart_mm
    print(f"noisy log: E_rms {errors}; decisions {record['identification'].get('chosen')}, "
          f"{record['correction']['chosen']}")
    assert errors["gnn"] * 10 <= errors["nominal"]


def test_pycontrol_identify_writes_an_artifact_from_a_log(fmu, tmp_path):
    """`pycontrol identify LOG --out FILE`: the file loads through the one loader as an
    identified model whose friction coefficients are the plant's (oracle: its true
    parameters); a log that is not one is refused in one line, exit 2."""
    from pycontrol.cli import main
    from pycontrol.control.artifacts import load_artifact
    from pycontrol.learning.identify import IdentifiedModel

    run = drive(ctl.NominalInverse(NOMINAL), fixed_period(Circle((0.28, 0.14), 0.025), period=6.0),
                params={**PLANT_A, **LIMITS}, fmu=fmu)
    r = run.result
    log = tmp_path / "arm.csv"
    np.savetxt(log, np.column_stack([r.t, r.u, r.q, r.tau]), delimiter=",", comments="", fmt="%.17g",
               header="t[s],u1[rad],u2[rad],q1[rad],q2[rad],tau1[N.m],tau2[N.m]")
    nominal = tmp_path / "nominal.toml"
    nominal.write_text('path = { kind = "circle", centre = [0.28, 0.14], radius = 0.02 }\n'
                       'timing = { law = "fixed_period", period = 6.0 }\n'
                       'limits = { tau_max = [3.0, 3.0] }\n[controllers]\ncompare = ["nominal"]\n'
                       '[nominal]\nbase = "paper"\nparameters = { D1 = 8.0, D2 = 8.0, mu1 = 0.32, mu2 = 0.32 }\n')
    out = tmp_path / "identified.json"
    assert main(["identify", str(log), "--nominal", str(nominal), "--tau-max", "3,3", "--out", str(out)]) == 0
    result = load_artifact(out, expect=IdentifiedModel)
    true = coefficients(_true())
    for name in ("coulomb1", "coulomb2", "static1", "static2"):
        assert result.coefficients()[name] == pytest.approx(true[name], rel=0.01), name
    (tmp_path / "bad.csv").write_text("t[s],u1[rad]\n0,0\n")
    assert main(["identify", str(tmp_path / "bad.csv"), "--out", str(tmp_path / "x.json")]) == 2


def test_a_scenario_trains_gnn_from_a_log(fmu, tmp_path):
    """`[training] log = FILE`: the log's samples are the teaching patterns (nothing is
    driven for training); gnn then runs on the plant, at least 10x better than the nominal
    inverse (its own run is the oracle) on a circle inside what the log covered."""
    import pycontrol

    run = drive(ctl.NominalInverse(NOMINAL), fixed_period(Circle((0.28, 0.14), 0.025), period=6.0),
                params={**PLANT_A, **LIMITS}, fmu=fmu)
    r = run.result
    np.savetxt(tmp_path / "arm.csv", np.column_stack([r.t, r.u, r.q, r.tau]), delimiter=",", comments="",
               fmt="%.17g", header="t[s],u1[rad],u2[rad],q1[rad],q2[rad],tau1[N.m],tau2[N.m]")
    plant = ", ".join(f"{k} = {v}" for k, v in PLANT_A.items())
    (tmp_path / "s.toml").write_text(
        'path = { kind = "circle", centre = [0.28, 0.14], radius = 0.02 }\n'
        'timing = { law = "fixed_period", period = 7.0 }\n'
        f'limits = {{ tau_max = [3.0, 3.0] }}\nplant = {{ {plant} }}\n'
        '[nominal]\nbase = "paper"\nparameters = { D1 = 8.0, D2 = 8.0, mu1 = 0.32, mu2 = 0.32 }\n'
        '[controllers]\ncompare = ["nominal", "identified", "gnn"]\n'
        '[training]\nlog = "arm.csv"\n')
    result = pycontrol.run(tmp_path / "s.toml", cache=None)
    errors = {n: result.e_rms_cart_mm(n) for n in ("nominal", "identified", "gnn")}
    print(f"trained from a log: E_rms {errors}")
    assert errors["gnn"] * 10 <= errors["nominal"] and errors["identified"] * 10 <= errors["nominal"]


PLANTS = {  # the mismatch set's plants (scenarios/mismatch*.toml), their models and torque limits
    "A": (PLANT_A, "{ D1 = 8.0, D2 = 8.0, mu1 = 0.32, mu2 = 0.32 }", (3.0, 3.0), 10.0),  # slower: D = 12
    "B": ({"lg2": 0.12, "JM1": 5.0e-7, "JM2": 3.5e-7}, "{}", (2.0, 1.0), 2.0),
    "C": ({"m1": 2.574, "m2": 1.971, "Kt1": 0.1092, "Kt2": 0.06405, "D1": 0.004, "D2": 0.004, "mu1": 0.0004,
           "mu2": 0.0004}, "{ D1 = 0.008, D2 = 0.008, mu1 = 0.0008, mu2 = 0.0008 }", (2.0, 1.0), 2.0),
}


@pytest.mark.slow
#: B and C have the same nominal model and limits, and A those of ``designed_patterns``: one
#: design each (xdist_group: one worker designs it, the other test finds it in the cache)
@pytest.mark.parametrize("plant", [pytest.param(p, marks=pytest.mark.xdist_group("design B, C" if p in "BC" else
                                                                                 "design A"))
                                   for p in sorted(PLANTS)])
def test_a_designed_plan_for_one_region_carries_over_the_workspace(plant, tmp_path, fmu_path, cache):
    """`pycontrol plan` for the region around (0.29, 0.14) m (one start: a quick design),
    then gnn trained on that plan: at least 30x better than the nominal inverse (its own
    run the oracle) on two circles elsewhere in the reachable workspace, as fast as the
    plant's torque limits allow (none saturates: checked). The run's cache holds the designs
    by content: plants with the same nominal model and limits (B, C; A and
    ``designed_patterns``) share one."""
    import pycontrol
    from pycontrol.cli import main

    params, nominal, tau, fast_period = PLANTS[plant]
    top = (f'limits = {{ tau_max = [{tau[0]}, {tau[1]}] }}\n'
           f'plant = {{ {", ".join(f"{k} = {v}" for k, v in params.items())} }}\n'
           f'[nominal]\nbase = "paper"\nparameters = {nominal}\n')
    (tmp_path / "model.toml").write_text('path = { kind = "circle", centre = [0.29, 0.14], radius = 0.02 }\n'
                                         'timing = { law = "fixed_period", period = 6.0 }\n' + top
                                         + '[controllers]\ncompare = ["nominal"]\n')
    assert main(["plan", "--region", "0.29,0.14,0.08", "--tau-max", f"{tau[0]},{tau[1]}", "--starts", "1",
                 "--nominal", str(tmp_path / "model.toml"), "--out", str(tmp_path / "plan.toml"),
                 "--cache", str(cache.root)]) == 0
    for i, (centre, radius, period) in enumerate((((0.20, 0.27), 0.03, 6.0), ((0.36, -0.02), 0.02, fast_period))):
        scenario = tmp_path / f"far{i}.toml"
        scenario.write_text(f'path = {{ kind = "circle", centre = [{centre[0]}, {centre[1]}], radius = {radius} }}\n'
                            f'timing = {{ law = "fixed_period", period = {period} }}\n' + top
                            + '[controllers]\ncompare = ["nominal", "gnn"]\n[training]\nplan = "plan.toml"\n')
        result = pycontrol.run(scenario, cache=cache)
        errors = {n: result.e_rms_cart_mm(n) for n in ("nominal", "gnn")}
        assert not any(r.saturated for r in result.controllers.values()), "the test circle must be feasible"
        print(f"plant {plant}, circle at {centre}: E_rms {errors}, gain {errors['nominal'] / errors['gnn']:.3g}")
        assert errors["gnn"] * 30 <= errors["nominal"]
