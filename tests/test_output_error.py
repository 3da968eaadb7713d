"""Output-error identification (pycontrol.learning.output_error) from noisy logs made from
the plant FMU: encoder steps of 1e-6 rad plus white noise, no torque columns, three
motions of one region. Oracles: the plant FMU (its motion, integrated by CVODE) and the
plant's true parameters (their command coefficients); never the estimator's own report."""

import json

import casadi as ca
import numpy as np
import pytest

from pycontrol.control import controllers as ctl
from pycontrol.control.drive import drive
from pycontrol.learning.identify import coefficients
from pycontrol.model.dynamics import NominalModel

#: the mismatch set's plants A and C (tests/test_identify.py), their models and limits
PLANT_A = ({"m2": 2.628, "Kt1": 0.0936, "Kt2": 0.0549, "D1": 12.0, "D2": 12.0, "mu1": 0.48, "mu2": 0.48,
            "mu_s1": 0.24, "mu_s2": 0.24, "v_st": 0.02}, {"D1": 8.0, "D2": 8.0, "mu1": 0.32, "mu2": 0.32}, (3.0, 3.0))
PLANT_C = ({"m1": 2.574, "m2": 1.971, "Kt1": 0.1092, "Kt2": 0.06405, "D1": 0.004, "D2": 0.004, "mu1": 0.0004,
            "mu2": 0.0004}, {"D1": 0.008, "D2": 0.008, "mu1": 0.0008, "mu2": 0.0008}, (2.0, 1.0))
#: three motions of one region around (0.29, 0.14) m: the paper's training curve, a circle
#: and a rounded rectangle (the minimum-time law under 70 % of the torque limits)
PLAN = """[training]
path = { kind = "training_curve", centre = [0.28, 0.12], radius = 0.02, harmonic = 2 }
period = 10.0
motions = [
  { path = { kind = "circle", centre = [0.29, 0.14], radius = 0.04 }, period = 9.0 },
  { path = { kind = "polyline", points = [[0.26, 0.10], [0.33, 0.10], [0.33, 0.17], [0.26, 0.17], [0.26, 0.10]], corner = { eps_max = 0.002 } }, law = "optimal", v_s = 0.04 },
]
"""
HEADER = "time_s,cmd1_rad,cmd2_rad,enc1_rad,enc2_rad"
COLUMNS = ["t=time_s", "u1=cmd1_rad", "u2=cmd2_rad", "q1=enc1_rad", "q2=enc2_rad"]
ROLES = dict(c.split("=") for c in COLUMNS)
#: (inertias and damping, Coulomb and static) relative tolerances per noise level
TOLERANCE = {1e-6: (0.005, 0.02), 1e-5: (0.03, 0.10)}


def _models(plant):
    values, nominal, _ = plant
    model = NominalModel(nominal, sign_smoothing=1e-3)
    return model, NominalModel({**model.parameters, **values}, sign_smoothing=1e-3)


def make_logs(folder, plant, noise, fmu, *, shift=0, seed=0):
    """Three logs of ``plant`` (1 kHz, angles rounded to 1e-6 rad encoder steps plus white
    noise of std ``noise``, the commands those of the nominal inverse, this file's own
    column names); ``shift`` delays the angles by that many samples (a planted fault)."""
    from pycontrol.experiment.plans import plan_trajectories, read_plan
    from pycontrol.experiment.scenario import Limits
    from pycontrol.experiment.synthetic_logs import simulated_logs

    model, _ = _models(plant)
    limits = plant[2]
    (folder / "plan.toml").write_text(PLAN)
    motions = plan_trajectories(read_plan(folder / "plan.toml"), base_dir=folder, model=model,
                                limits=Limits(tau_max=[0.7 * x for x in limits]))
    return simulated_logs(folder, motions, model=model, plant={**plant[0], "tau_max1": limits[0],
                                                               "tau_max2": limits[1]},
                          fmu=fmu, noise=noise, seed=seed, shift=shift, header=HEADER)


def misses(identified, plant, noise, *, skip=()) -> list[str]:
    """The command coefficients (all but ``skip``) further from the plant's true ones than
    :data:`TOLERANCE` allows (empty: the identification holds)."""
    _, true = _models(plant)
    inertial, friction = TOLERANCE[noise]
    want, got = coefficients(true), identified.coefficients()
    out = []
    for name, value in want.items():
        if name in skip:
            continue
        tolerance = friction if name.startswith(("coulomb", "static")) else inertial
        if abs(got[name] / value - 1) > tolerance:
            out.append(f"{name}: {got[name]:.6g}, true {value:.6g} ({got[name] / value - 1:+.2%})")
    return out


def test_the_model_simulated_from_the_plants_states_follows_the_plant_fmu(fmu):
    """The derived model integrated under the held commands (Runge-Kutta, the substeps the
    stiffness asks for), from the FMU's state at each segment's start, at plant A's true
    parameters: within 1e-8 rad of the FMU's angles (CVODE) over every 0.2 s segment."""
    from pycontrol.learning import output_error as oe
    from pycontrol.motion.paths import Circle
    from pycontrol.motion.trajectory import fixed_period

    values, _, limits = PLANT_A
    _, true = _models(PLANT_A)
    r = drive(ctl.NominalInverse(true), fixed_period(Circle((0.28, 0.14), 0.03), period=5.0), fmu=fmu,
              params={**values, "tau_max1": limits[0], "tau_max2": limits[1]}).result
    log = oe.AngleLog(t=r.t, u=r.u, q=r.q, h=1e-3, name="circle")
    segments = oe._segments([log], 200)
    at_limit = np.array([np.abs(r.tau[a:a + 201]).max() >= 0.999 * limits[0] for a in segments.start])
    segments = segments.select(~at_limit)  # (the model below saturation does not hold there)
    assert len(segments) >= 10
    steps = oe.substeps(true, r.q, 1e-3)
    problem = oe._Problem(true, segments, 1e-3, np.ones(2), steps)
    x0 = np.column_stack([r.q[segments.start], r.qd[segments.start]])
    error = np.abs(problem.residual(true.p, x0)).max()
    print(f"{len(segments)} segments, {steps} Runge-Kutta steps per hold: max |q_model - q_fmu| {error:.2e} rad")
    assert error <= 1e-8


@pytest.mark.slow
def test_three_noisy_logs_with_their_own_columns_identify_plant_a_through_the_cli(fmu, tmp_path, capsys, monkeypatch):
    """`pycontrol identify a.csv b.csv c.csv --column ...` on plant A's logs at 1e-6 rad:
    every command coefficient within 0.5 % (inertias, damping) and 2 %
    (Coulomb, static) of the plant's; the console says the noise level it found (within 25 % of the logs' own,
    1e-6 rad and the encoder steps) and the residual against it. The same logs fitted with
    the simulated model's Coriolis sign flipped (a planted fault) miss those tolerances."""
    from pycontrol.cli import main
    from pycontrol.control.artifacts import load_artifact
    from pycontrol.learning.identify import IdentifiedModel

    logs = make_logs(tmp_path, PLANT_A, 1e-6, fmu)
    (tmp_path / "model.toml").write_text(
        'path = { kind = "circle", centre = [0.29, 0.14], radius = 0.02 }\n'
        'timing = { law = "fixed_period", period = 6.0 }\nlimits = { tau_max = [3.0, 3.0] }\n'
        '[controllers]\ncompare = ["nominal"]\n'
        '[nominal]\nbase = "paper"\nparameters = { D1 = 8.0, D2 = 8.0, mu1 = 0.32, mu2 = 0.32 }\n')
    out = tmp_path / "identified.json"
    args = ["identify", *map(str, logs), "--nominal", str(tmp_path / "model.toml"), "--out", str(out)]
    for column in COLUMNS:
        args += ["--column", column]
    assert main(args) == 0
    said = capsys.readouterr().out
    print(said)
    identified = load_artifact(out, expect=IdentifiedModel)
    assert identified.method == "output_error"
    assert misses(identified, PLANT_A, 1e-6) == []
    noise = np.array(json.loads(out.read_text())["residual_rms"]["noise"])
    expected = np.sqrt(1e-12 + 1e-12 / 12)  # white noise and the encoder's rounding
    assert np.all(np.abs(noise / expected - 1) < 0.25), noise
    assert "noise level of the angles (from the data)" in said and "explains the logs to the noise level" in said
    # the held-out judge of logs (angle_errors): the plant's true parameters predict a log's
    # angles to its noise level (the logs' own: 1), the nominal ones do not
    from pycontrol.learning import output_error as oe
    from pycontrol.learning.logs import read_logs

    model, true = _models(PLANT_A)
    judged = oe.angle_errors(model, [true, model], read_logs(logs[-1:], columns=ROLES), tau_max=PLANT_A[2],
                             steps=identified.metadata["substeps"])
    print(f"angle error on {logs[-1].name} [noise levels]: true parameters {judged[0]:.3g}, nominal {judged[1]:.3g}")
    assert 0.75 < judged[0] < 1.33 and judged[1] > 3
    # a planted fault: the simulated model's centrifugal and Coriolis terms with their sign
    # flipped (qdd(q, qd) -> 2 qdd(q, 0) - qdd(q, -qd) flips the even part of the command in
    # qd beyond its value at rest); its own kernels (another KERNEL_FORM), the same logs
    monkeypatch.setattr(oe, "KERNEL_FORM", oe.KERNEL_FORM + " (test: Coriolis sign flipped)")
    forward = oe._forward

    def flipped(model, q, qd, u, p):
        rest = forward(model, q, 0 * qd, u, p)
        return ca.vertcat(qd, 2 * rest[2:] - forward(model, q, -qd, u, p)[2:])
    monkeypatch.setattr(oe, "_forward", flipped)
    oe._step_functions.cache_clear()
    oe._kernels.cache_clear()
    faulty = oe.identify_logs(model, read_logs(logs, columns=ROLES), tau_max=PLANT_A[2])
    oe._step_functions.cache_clear()
    oe._kernels.cache_clear()
    print("\n".join(faulty.report()))
    assert misses(faulty, PLANT_A, 1e-6) != []


@pytest.mark.slow
def test_plant_c_at_ten_times_the_noise_and_a_planted_shift(fmu, tmp_path):
    """Plant C's logs at 1e-5 rad: every coefficient within 3 % (inertias, damping) and
    10 % (static) but the Coulomb levels: plant C's 4e-4 N.m is 1.7e-6 rad of command, its
    effect on the angles below this noise, and not judged here. The same logs at 1e-6 rad with the angles one sample late
    against the commands (a planted fault) fail the 1e-6 tolerances, and the report says
    the residual is above the noise."""
    from pycontrol.learning.logs import read_logs
    from pycontrol.learning.output_error import identify_logs

    model, _ = _models(PLANT_C)
    noisy = identify_logs(model, read_logs(make_logs(tmp_path, PLANT_C, 1e-5, fmu), columns=ROLES), tau_max=PLANT_C[2])
    print("\n".join(noisy.report()))
    assert misses(noisy, PLANT_C, 1e-5, skip=("coulomb1", "coulomb2")) == []
    (tmp_path / "shifted").mkdir()
    shifted = identify_logs(model, read_logs(make_logs(tmp_path / "shifted", PLANT_C, 1e-6, fmu, shift=1),
                                                   columns=ROLES),
                            tau_max=PLANT_C[2])
    print("\n".join(shifted.report()))
    assert misses(shifted, PLANT_C, 1e-6) != []
    assert any("the model lacks something there" in line for line in shifted.trust)
