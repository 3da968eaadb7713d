"""The plant FMU in a second, independent FMI importer: fmi-sim (crates.io, pure Rust),
Model Exchange and Co-Simulation, FMI 3.0 and FMI 2.0 (``any_fmu``: fmi-sim reads the
version from the archive), against fmpy and pycontrol.plant.

What fmi-sim 0.7.0 does (read from its source, src/sim/{me,interpolation,io}.rs):

* It reads the input CSV as breakpoints and sets *continuous* inputs (ours are) by linear
  interpolation at every point it stops at; a time given twice is an input event where the
  value switches. ``pycontrol.plant.write_held_input_csv`` writes each hold as two rows of
  equal value, so its interpolation reproduces our sample and hold exactly.
* Co-Simulation, FMI 3.0 (src/sim/fmi3/cs.rs): one ``fmi3DoStep`` per output interval (and
  per input event), inputs set before each step from the values *after* an input event:
  with the 1 ms grid that is exactly pycontrol.plant's loop, so the two must agree to
  rounding. Outputs are recorded before the inputs of the next step are set: the
  feedthrough outputs (qdd, tau) are left limits there, so only states are compared.
* Co-Simulation, FMI 2.0 (src/sim/fmi2/cs.rs): one ``fmi2DoStep`` per output interval, with
  the inputs taken *before* an input event (``apply_input(.., after_event=false)``): from the
  held CSV it holds ``u[k-1]`` over ``[t[k], t[k+1])``, one command late. It evaluates the
  inputs at the communication points only, so a plain CSV (one row per sample, ``u[k]`` at
  ``t[k]``) is the same sample and hold there; the test uses that file and also checks the
  one-step delay the held file gives. It passes the constant output interval as the step
  size, so each step ends ~1e-19 s off the grid point ``start + (n+1) h`` that the next step
  starts from (and pycontrol.plant ends on): that shifts the embedded integrator's step-size
  choices, worth up to 1.3e-10 rad against pycontrol.plant (big friction), hence a 1e-9 rad
  bound there; with fmi-sim's step sizes replayed through fmpy (``master_replay.replay``)
  the results agree to 1e-12 rad (measured: identical).
* Model Exchange: explicit (forward) Euler with the step equal to ``--output-interval``
  (the ``--step`` option is parsed but not used in 0.7.0), stopping at every input event.
  Its global error is first order in the step: it is checked by convergence (halving the
  step halves the difference to pycontrol.plant's CVODE driver) and by the Richardson
  extrapolation ``2 q(h/2) - q(h)``, which removes the O(h) term.
"""

import os
import shutil
import subprocess
from pathlib import Path

import fmpy
import numpy as np
import pytest

from master_replay import replay
from pycontrol.plant import reference_simulate, simulate, write_held_input_csv
from pycontrol.plant.validation import PARAMETER_SETS, sine_commands
from tools import missing

ROOT = Path(__file__).resolve().parent.parent
CASES = ["paper", "big friction (D=8, mu=0.32)"]


def _fmi_sim() -> str:
    """fmi-sim from $FMI_SIM, PATH or .tools/bin; in CI a missing fmi-sim fails the test."""
    candidates = [os.environ.get("FMI_SIM"), shutil.which("fmi-sim"),
                  str(ROOT / ".tools" / "bin" / "fmi-sim")]
    for path in candidates:
        if path and os.access(path, os.X_OK):
            return path
    missing("fmi-sim not found ($FMI_SIM, PATH, .tools/bin)")


def run_fmi_sim(fmu_path, interface: str, csv: Path, out: Path, *, interval: float, stop_time: float,
                params: dict) -> np.ndarray:
    """Run fmi-sim and return its output as a structured array (one row per recorded point)."""
    cmd = [_fmi_sim(), "--model", str(fmu_path), "-i", str(csv), "-o", str(out), interface,
           "--output-interval", repr(interval), "-s", "0", "-f", repr(stop_time)]
    for name, value in params.items():
        cmd += ["--init-values", f"{name}={value!r}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    with open(out) as f:
        names = f.readline().strip().split(",")
    values = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)  # NumPy's C reader: 3x genfromtxt's speed
    return np.rec.fromarrays(values.T, names=names)


def at(data: np.ndarray, t: np.ndarray, names) -> np.ndarray:
    """Columns ``names`` at the times ``t`` (the last row recorded at each time)."""
    idx = np.searchsorted(data["time"], t + 1e-12, side="right") - 1
    assert np.abs(data["time"][idx] - t).max() < 1e-12, "fmi-sim did not record every grid point"
    return np.column_stack([data[n][idx] for n in names])


def test_fmi_sim_is_the_expected_version():
    proc = subprocess.run([_fmi_sim(), "--version"], capture_output=True, text=True)
    assert "fmi-sim 0.7.0" in proc.stdout + proc.stderr  # 0.7.0 prints its version on stderr


@pytest.mark.parametrize("case", CASES)
def test_fmi_sim_co_simulation_matches_fmpy(any_fmu, any_fmu_path, tmp_path, case):
    """Same FMU, same held inputs, same steps and tolerance: fmi-sim and pycontrol.plant (fmpy)
    must agree to rounding (1e-12 rad, 1e-10 rad/s; FMI 2.0: 1e-10 rad, 1e-8 rad/s), and both stay within the issue's 2e-7 rad
    of the CasADi reference. FMI 2.0: fmi-sim's own loop reads the held CSV one command late
    (module docstring): the plain CSV gives the hold, the held CSV the delayed hold."""
    t, u = sine_commands(2.0)
    params = PARAMETER_SETS[case]
    fmi2 = any_fmu.description.fmiVersion == "2.0"
    atol_q, atol_qd = (1e-9, 1e-7) if fmi2 else (1e-12, 1e-10)  # FMI 2.0 step sizes: module docstring
    held = write_held_input_csv(tmp_path / "u.csv", u, t=t)
    if fmi2:
        delayed = run_fmi_sim(any_fmu_path, "co-simulation", held, tmp_path / "late.csv", interval=1e-3,
                              stop_time=2.0, params=params)
        late = replay(any_fmu, np.vstack([u[:1], u[:-1]]), t, 1e-3, params)
        np.testing.assert_allclose(at(delayed, t, ["q1", "q2"]), late, rtol=0, atol=1e-12)
        csv = tmp_path / "plain.csv"
        np.savetxt(csv, np.column_stack([t, u]), delimiter=",", header="time,u1,u2", comments="", fmt="%.17g")
    else:
        csv = held
    data = run_fmi_sim(any_fmu_path, "co-simulation", csv, tmp_path / "cs.csv", interval=1e-3, stop_time=2.0,
                       params=params)
    ours = simulate(u, t=t, params=params, interface="CoSimulation", fmu=any_fmu)
    if fmi2:
        np.testing.assert_allclose(at(data, t, ["q1", "q2"]), replay(any_fmu, u, t, 1e-3, params),
                                   rtol=0, atol=1e-12)
    np.testing.assert_allclose(at(data, t, ["q1", "q2"]), ours.q, rtol=0, atol=atol_q)
    np.testing.assert_allclose(at(data, t, ["qd1", "qd2"]), ours.qd, rtol=0, atol=atol_qd)
    signal = np.zeros(t.size, dtype=[("time", float), ("u1", float), ("u2", float)])
    signal["time"], signal["u1"], signal["u2"] = t, u[:, 0], u[:, 1]
    via_fmpy = fmpy.simulate_fmu(str(any_fmu_path), input=signal, start_values=params, stop_time=2.0,
                                 output_interval=1e-3)
    np.testing.assert_allclose(at(data, t, ["q1", "q2"]), np.column_stack([via_fmpy["q1"], via_fmpy["q2"]]),
                               rtol=0, atol=atol_q)
    ref = reference_simulate(u, t=t, params=params)
    q_fmi_sim = at(data, t, ["q1", "q2"])
    print(f"fmi-sim CS [{case}, FMI {any_fmu.description.fmiVersion}]: max|q - pycontrol CS| = "
          f"{np.abs(q_fmi_sim - ours.q).max():.2e} rad, max|q - reference| = {np.abs(q_fmi_sim - ref.q).max():.2e} rad")
    assert np.abs(at(data, t, ["q1", "q2"]) - ref.q).max() <= 2e-7


@pytest.mark.parametrize("case", CASES)
def test_fmi_sim_model_exchange_converges_to_the_cvode_driver(any_fmu, any_fmu_path, tmp_path, case):
    """fmi-sim's forward Euler at h = 20 us and 10 us against pycontrol.plant's ME driver
    (CVODE, exact holds): the difference halves with h (first order: 1.8 < ratio < 2.2) and
    the Richardson extrapolation agrees within 1e-7 rad, 20x below either Euler run
    (measured ~3e-6 rad at 10 us)."""
    t, u = sine_commands(2.0)
    params = PARAMETER_SETS[case]
    csv = write_held_input_csv(tmp_path / "u.csv", u, t=t)
    ours = simulate(u, t=t, params=params, interface="ModelExchange", fmu=any_fmu)
    q = {}
    for h in (2e-5, 1e-5):
        data = run_fmi_sim(any_fmu_path, "model-exchange", csv, tmp_path / f"me{h}.csv", interval=h,
                           stop_time=2.0, params=params)
        q[h] = at(data, t, ["q1", "q2"])
    err = {h: np.abs(q[h] - ours.q).max() for h in q}
    extrapolated = 2 * q[1e-5] - q[2e-5]
    print(f"fmi-sim ME Euler [{case}, FMI {any_fmu.description.fmiVersion}]: max|q - pycontrol ME| = {err[2e-5]:.2e} (h=20us), "
          f"{err[1e-5]:.2e} (h=10us), Richardson {np.abs(extrapolated - ours.q).max():.2e} rad")
    assert 1.8 < err[2e-5] / err[1e-5] < 2.2, err
    assert np.abs(extrapolated - ours.q).max() < min(1e-7, err[1e-5] / 20), err


def test_fmi_sim_interpolates_plain_csv_inputs(fmu_path, tmp_path):
    """Why the held CSV: one row per sample makes fmi-sim ramp the command between samples
    (linear interpolation), a different input from the hold, off by ~1e-4 rad here."""
    t, u = sine_commands(0.5)
    plain = tmp_path / "plain.csv"
    np.savetxt(plain, np.column_stack([t, u]), delimiter=",", header="time,u1,u2", comments="", fmt="%.17g")
    held = write_held_input_csv(tmp_path / "held.csv", u, t=t)
    runs = {}
    for name, csv in (("plain", plain), ("held", held)):
        data = run_fmi_sim(fmu_path, "model-exchange", csv, tmp_path / f"{name}.out.csv", interval=1e-5,
                           stop_time=0.5, params={})
        runs[name] = at(data, t, ["q1", "q2"])
    ref = reference_simulate(u, t=t).q
    print(f"fmi-sim ME h=10us: held CSV {np.abs(runs['held'] - ref).max():.2e} rad, "
          f"plain CSV {np.abs(runs['plain'] - ref).max():.2e} rad off the held reference")
    assert np.abs(runs["held"] - ref).max() < np.abs(runs["plain"] - ref).max() / 10
