"""Teaching patterns from a CSV log (pycontrol.learning.logs), against the FMU's own motion.

The oracle: the plant driven by the exact nominal inverse (plant = nominal model) along
the training curve, sampled at the hold instants (the log) and at the hold midpoints (the
truth the patterns are compared with: the FMU's q, qd, qdd at t_k + dt/2 under u_k).

Where the tolerances come from. The log holds the motion at the hold instants only, and
the plant's acceleration jumps there (the command changes), so from the log nothing is
known inside a hold beyond its averages: (q_k+1 - q_k)/dt and (qd_k+1 - qd_k)/dt of the
exact signals. Those differ from the FMU's midpoint values by a floor no estimator can
beat (measured: up to 1.8e-5 rad/s on qd, 3.3e-3 rad/s^2 on qdd); the smooth estimate
is compared with the hold averages to a filter tolerance, and with the FMU's midpoint
values to that tolerance plus the sample's own floor. The command that matters for
identification is exact on the hold average (the servo law is linear in qd, qdd:
nominal inverse of the averaged motion = u_k to 1e-8 rad, checked below).
"""

import math

import numpy as np
import pytest

from pycontrol.control import controllers as ctl
from pycontrol.control.drive import drive
from pycontrol.errors import ContourError
from pycontrol.learning.logs import DEFAULT_COLUMNS, LogError, read_log
from pycontrol.model.dynamics import NominalModel
from pycontrol.motion.paths import TrainingCurve
from pycontrol.motion.trajectory import fixed_period

FRICTION = {"D1": 0.008, "D2": 0.008, "mu1": 0.0008, "mu2": 0.0008}
NOMINAL = NominalModel(FRICTION, sign_smoothing=1e-3)
TRAINING = fixed_period(TrainingCurve((0.28, 0.12), 0.02, harmonic=3), period=10.0)
DT = 1e-3
BASIC = ("t[s]", "u1[rad]", "u2[rad]", "q1[rad]", "q2[rad]")
# filter tolerances on the interior (outside 3/cutoff of the ends), Butterworth 4 at 10 Hz,
# against the hold averages of the exact signals; measured 6.6e-7 rad/s, 6.4e-5 rad/s^2
# (the end transients, decayed to this at 0.3 s); the pass band's own error (f/fc)^8 on
# the motion's < 1 Hz content is ~1e-8 relative, central differences add (2 pi f dt)^2/6
QD_TOL, QDD_TOL = 1.5e-6, 1.5e-4


def rms(x):
    return np.sqrt(np.mean(np.square(x), axis=0))


def write(path, header, columns, fmt="%.17g"):
    np.savetxt(path, np.column_stack(columns), delimiter=",", header=",".join(header), comments="", fmt=fmt)
    return path


@pytest.fixture(scope="module")
def run(fmu):
    return drive(ctl.NominalInverse(NOMINAL), TRAINING, params=FRICTION, fmu=fmu, substeps=2, hold="midpoint")


@pytest.fixture(scope="module")
def truth(run):
    r, m = run.result, run.midpoints
    return {"t": m.t, "q": m.q, "qd": m.qd, "qdd": m.qdd, "u": m.u,
            "qd_avg": np.diff(r.q, axis=0) / DT, "qdd_avg": np.diff(r.qd, axis=0) / DT}


@pytest.fixture(scope="module")
def clean(run, tmp_path_factory):
    r = run.result
    path = write(tmp_path_factory.mktemp("log") / "clean.csv", BASIC, [r.t, r.u, r.q])
    return read_log(path)


def test_hold_average_is_an_exact_pattern(truth):
    """The premise: u_k is the nominal inverse of the hold-averaged motion (plant = model)."""
    u = NOMINAL.inverse(truth["q"], truth["qd_avg"], truth["qdd_avg"])["u"]
    assert np.abs(u - truth["u"]).max() < 1e-8
    mass = NominalModel({**FRICTION, "m1": 1.1 * NOMINAL.parameters["m1"], "m2": 1.1 * NOMINAL.parameters["m2"]},
                        sign_smoothing=1e-3)
    assert (rms(mass.inverse(truth["q"], truth["qd"], truth["qdd"])["u"] - truth["u"]) > 1e-6).all()


def test_clean_log_gives_the_fmus_motion(clean, truth):
    p = clean
    np.testing.assert_allclose(p.t, truth["t"], atol=1e-12)
    np.testing.assert_array_equal(p.u, truth["u"])
    v = p.valid.all(axis=1)
    assert v.sum() == 10000 - 2 * 300 and not p.valid[:300].any() and not p.valid[-300:].any()
    assert np.abs(p.q - truth["q"])[v].max() < 1e-8
    assert np.abs(p.qd - truth["qd_avg"])[v].max() < QD_TOL
    assert np.abs(p.qdd - truth["qdd_avg"])[v].max() < QDD_TOL
    floor_qd, floor_qdd = np.abs(truth["qd_avg"] - truth["qd"]), np.abs(truth["qdd_avg"] - truth["qdd"])
    assert (np.abs(p.qd - truth["qd"]) <= floor_qd + QD_TOL)[v].all()
    assert (np.abs(p.qdd - truth["qdd"]) <= floor_qdd + QDD_TOL)[v].all()
    # what identification sees: the nominal inverse of the derived motion vs the command applied
    du = NOMINAL.inverse(p.q, p.qd, p.qdd)["u"] - truth["u"]
    assert np.abs(du[v]).max() < 1e-7


def noise_std(sigma, fs, fc, n):
    """Std of the n-th derivative of white noise (std sigma at rate fs) after an ideal
    low-pass at fc: sigma^2 (2/fs) int_0^fc (2 pi f)^(2n) df."""
    return sigma * math.sqrt(2 / fs * (2 * math.pi) ** (2 * n) * fc ** (2 * n + 1) / (2 * n + 1))


def test_noisy_log_errors_are_the_filtered_noise_and_identification_stays_meaningful(run, truth, clean, tmp_path):
    """Encoder steps of 1e-6 rad plus white noise of 1e-6 rad. The filter is linear, so the
    noisy estimate minus the clean one is the filter applied to the noise: its RMS must
    match the band-limited white-noise formula (variance 1e-12 + (1e-6)^2/12 for the
    rounding), and the command error of the nominal inverse on the derived motion must
    stay a small part (< 1/4) of what a 10 % mass change makes."""
    r = run.result
    rng = np.random.default_rng(20261220)
    q = np.round(r.q / 1e-6) * 1e-6 + 1e-6 * rng.standard_normal(r.q.shape)
    p = read_log(write(tmp_path / "noisy.csv", BASIC, [r.t, r.u, q]))
    v = p.valid.all(axis=1)
    sigma = math.sqrt(1e-12 + 1e-12 / 12)
    for name, order in (("q", 0), ("qd", 1), ("qdd", 2)):
        e = (getattr(p, name) - getattr(clean, name))[v]
        predicted = noise_std(sigma, 1 / DT, 10.0, order)
        assert (rms(e) > 0.5 * predicted).all() and (rms(e) < 1.5 * predicted).all(), (name, rms(e), predicted)
        assert np.abs(e).max() < 6 * predicted
    du = (NOMINAL.inverse(p.q, p.qd, p.qdd)["u"] - NOMINAL.inverse(truth["q"], truth["qd"], truth["qdd"])["u"])[v]
    heavy = NominalModel({**FRICTION, "m1": 1.1 * NOMINAL.parameters["m1"], "m2": 1.1 * NOMINAL.parameters["m2"]},
                         sign_smoothing=1e-3)
    mismatch = (heavy.inverse(truth["q"], truth["qd"], truth["qdd"])["u"] - truth["u"])[v]
    assert (rms(du) < 0.25 * rms(mismatch)).all(), (rms(du), rms(mismatch))


def test_runs_own_csv_reads_as_a_log(run, truth, clean, tmp_path):
    """pycontrol run's CSV (the runner's writer): qd and torques given, extra columns ignored."""
    from pycontrol.experiment.runner import _write_csv

    path = _write_csv(run, tmp_path / "nominal.csv")
    p = read_log(path, tau_max=(2.0, 1.0))
    assert "given qd1 qd2" in p.source and len(p) == 10000
    v = p.valid.all(axis=1)
    assert v.sum() == 10000 - 600  # nothing saturated on this motion
    np.testing.assert_array_equal(p.u, truth["u"])
    # given qd: the mean of the hold's two ends, off the midpoint value by the within-hold
    # curvature (measured 5.5e-5 rad/s); qdd from the filtered given qd
    np.testing.assert_array_equal(p.qd, (run.result.qd[:-1] + run.result.qd[1:]) / 2)
    assert np.abs(p.qd - truth["qd"])[v].max() < 6e-5
    assert np.abs(p.qdd - truth["qdd_avg"])[v].max() < QDD_TOL
    derived = read_log(path, use_given=False)
    assert "given" not in derived.source
    np.testing.assert_allclose(derived.qd, clean.qd, atol=1e-12)
    np.testing.assert_allclose(derived.qdd, clean.qdd, atol=1e-9)
    saturated = read_log(path, tau_max=(2.0, 0.01))  # joint 2's limit below its torque
    assert saturated.valid[:, 0].sum() == v.sum() and saturated.valid[:, 1].sum() < v.sum() / 2


def test_uneven_log_is_resampled_commands_held(run, clean, tmp_path):
    """Extra samples inside some holds (the FMU at the midpoints, under the same command)
    make the steps uneven; the uniform grid at the median step lands on the hold instants
    again: commands by hold are the logged u_k, angles by spline the logged q_k."""
    r, m = run.result, run.midpoints
    extra = np.arange(1000, 9000, 7)
    t = np.concatenate([r.t, m.t[extra]])
    order = np.argsort(t)
    u = np.vstack([r.u, m.u[extra]])[order]
    q = np.vstack([r.q, m.q[extra]])[order]
    p = read_log(write(tmp_path / "uneven.csv", BASIC, [t[order], u, q]))
    assert "(resampled)" in p.source
    np.testing.assert_array_equal(p.u, clean.u)
    np.testing.assert_allclose(p.q, clean.q, atol=1e-12)
    np.testing.assert_allclose(p.qdd, clean.qdd, atol=1e-6)
    # a jittered clock: commands held from the previous logged instant
    tj = r.t[:2001] + np.where(np.arange(2001) % 3 == 1, 2e-4, 0.0)
    pj = read_log(write(tmp_path / "jitter.csv", BASIC, [tj, r.u[:2001], r.q[:2001]]), at="sample")
    k = np.arange(len(pj))
    expected = np.where(k % 3 == 1, k - 1, k)  # grid point k*dt falls before the late sample k
    np.testing.assert_array_equal(pj.u, r.u[expected])


def test_saturation_and_missing_torques(tmp_path):
    t = np.arange(400) * DT
    q = 0.3 + 0.1 * np.sin(2 * np.pi * t)
    tau1, tau2 = 0.5 * np.ones(400), 0.2 * np.ones(400)
    tau1[200] = -2.0
    path = write(tmp_path / "tau.csv", BASIC + ("tau1[N.m]", "tau2[N.m]"), [t, q, q, q, q, tau1, tau2])
    p = read_log(path, tau_max=(2.0, 1.0), edge=0.0)
    assert not p.valid[199, 0] and not p.valid[200, 0] and p.valid[[198, 201], 0].all() and p.valid[:, 1].all()
    s = read_log(path, tau_max=(2.0, 1.0), edge=0.0, at="sample")
    assert np.flatnonzero(~s.valid[:, 0]).tolist() == [200]
    bare = read_log(write(tmp_path / "bare.csv", BASIC, [t, q, q, q, q]), tau_max=(2.0, 1.0), edge=0.0)
    assert bare.valid.all() and "saturation not checked" in bare.source


def test_units_can_be_declared(run, clean, tmp_path):
    r = run.result
    header = ("t[ms]", "u1[deg]", "u2[deg]", "q1[deg]", "q2[deg]")
    path = write(tmp_path / "deg.csv", header, [r.t * 1e3, np.degrees(r.u), np.degrees(r.q)])
    p = read_log(path, units={"t": "ms", "u": "deg", "q": "deg"})
    np.testing.assert_allclose(p.qdd, clean.qdd, atol=1e-6)
    np.testing.assert_allclose(p.u, clean.u, atol=1e-15)
    mixed = write(tmp_path / "mixed.csv", ("t[s]", "u1[deg]", "u2[deg]", "q1[rad]", "q2[rad]"),
                  [r.t, np.degrees(r.u), r.q])
    np.testing.assert_allclose(read_log(mixed, units={"u": "deg"}).u, clean.u, atol=1e-15)
    with pytest.raises(LogError, match="the header says 'deg', units\\['q'\\] says 'rad'"):
        read_log(path, units={"t": "ms", "u": "deg", "q": "rad"})


# --- bad logs: one LogError naming the file, the column and the line ---------------------------

N = 200
T = np.arange(N) * DT
Q = 0.3 + 0.1 * np.sin(2 * np.pi * T)


def _bad(tmp_path, header=BASIC, t=T, u=Q, q=Q, edit=None):
    lines = [",".join(header)] + [",".join(f"{x:.17g}" for x in row)
                                   for row in np.column_stack([t, u, u, q, q])]
    if edit:
        edit(lines)
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def _cell(lines, row, col, text):
    """Data row ``row`` (1-based) is line row + 1; put ``text`` in column ``col``."""
    cells = lines[row].split(",")
    cells[col] = text
    lines[row] = ",".join(cells)


CASES = {
    "gap": (dict(t=np.where(np.arange(N) >= 60, T + 0.01, T)), ["'t[s]'", "line 62 (data row 61)", "gap"]),
    "time not increasing": (dict(t=np.where(np.arange(N) == 100, T[99], T)),
                            ["'t[s]'", "line 102 (data row 101)", "time not increasing"]),
    "nan": (dict(edit=lambda lines: _cell(lines, 10, 3, "nan")), ["'q1[rad]'", "line 11 (data row 10)", "NaN"]),
    "non-numeric": (dict(edit=lambda lines: _cell(lines, 20, 2, "abc")),
                    ["'u2[rad]'", "line 21 (data row 20)", "not a number", "'abc'"]),
    "missing column": (dict(header=("t[s]", "u1[rad]", "u2[rad]", "q_1[rad]", "q2[rad]")),
                       ["missing column 'q1[rad]'", "did you mean 'q_1[rad]'", "the file has: 't[s]'"]),
    "degrees by value": (dict(q=np.degrees(Q), u=np.degrees(Q)),
                         ["'q1[rad]'", "line 2 (data row 1)", "> 2 pi: degrees?"]),
    "degree header": (dict(header=("t[s]", "u1[rad]", "u2[rad]", "q1[deg]", "q2[rad]")),
                      ["'q1[deg]'", "not SI", "units={'q': 'deg'}"]),
    "commands in degrees": (dict(u=np.degrees(Q)),
                            ["'u1[rad]'", "57.3", "column 'q1[rad]'", "degrees while the angles are radians", "line "]),
    "command header unit": (dict(header=("t[s]", "u1[deg]", "u2[deg]", "q1[rad]", "q2[rad]")),
                            ["commands and angles in different units", "'u1[deg]'"]),
    "milliseconds": (dict(t=T * 1e3), ["'t[s]'", "looks like milliseconds", "units={'t': 'ms'}"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_log_raises_one_error_naming_column_and_line(case, tmp_path):
    kwargs, expected = CASES[case]
    path = _bad(tmp_path, **kwargs)
    with pytest.raises(LogError) as info:
        read_log(path)
    message = str(info.value)
    assert isinstance(info.value, ContourError) and str(path) in message
    for text in expected:
        assert text in message, (text, message)


def test_every_problem_of_a_file_in_one_error(tmp_path):
    def edit(lines):
        _cell(lines, 10, 3, "nan")
        _cell(lines, 30, 3, "x")
        _cell(lines, 50, 1, "")
        _cell(lines, 100, 0, "0")  # one step back; the step after it is no gap
    with pytest.raises(LogError) as info:
        read_log(_bad(tmp_path, edit=edit))
    e = info.value
    assert len(e.problems) == 4, e.problems
    assert any("'q1[rad]'" in p and "line 11 (data row 10)" in p for p in e.problems)
    assert any("'q1[rad]'" in p and "line 31 (data row 30)" in p for p in e.problems)
    assert any("'u1[rad]'" in p and "line 51 (data row 50)" in p for p in e.problems)
    assert any("'t[s]'" in p and "line 101 (data row 100)" in p for p in e.problems)


def test_default_columns_are_what_run_writes(run, tmp_path):
    """The log's default column names are the header `pycontrol run` writes (its CSV of a
    run, read back), accelerations excepted (run does not write them)."""
    from pycontrol.experiment.runner import _write_csv

    header = _write_csv(run, tmp_path / "run.csv").read_text().splitlines()[0].split(",")
    for role, name in DEFAULT_COLUMNS.items():
        if role.startswith("qdd"):
            continue
        assert name in header, (name, header)
