"""Wall time and accuracy of three ways to simulate the plant on the paper's 10 s test circle.

The circle (eq. 20: R = 2 cm, one turn in 10 s, centre (0.35, 0.15) m, inside the
workspace) is turned into joint commands by inverse kinematics (checked against eq. 7),
sampled every 1 ms and held (the plant's input semantics); the arm starts at rest on the
circle. Big friction (D = 8, mu = 0.32, Table 1 case 2). Output every 1 ms, 10 001 points.

Paths, timed side by side in this one run (best of ``--repeat`` runs each, the same for all):

* ``fmu``: the FMU's Co-Simulation, one ``fmi3DoStep`` per hold, through
  ``pycontrol.plant.simulate`` (the project's loop over fmpy's FMI 3.0 bindings,
  ``FMU3Slave``, with preallocated ctypes buffers: the headline) and, beside it, through
  ``fmpy.simulate_fmu``'s own loop (its input interpolation and recorder cost ~40 us per
  step), at the default experiment's tolerance (1e-11) and at a tenth of it;
* ``casadi``: the Modelica model's CasADi form in CasADi's IDAS (``pycontrol.plant.
  reference_simulate`` at the FMU's tolerance, atol 1e-2 of it), piecewise-constant
  controls on the grid;
* ``scipy``: SciPy's explicit Runge-Kutta integrators on a NumPy right-hand side of eqs.
  3-7 written here, restarted at every hold (the correct use with held inputs: no step may
  cross a command change), at the FMU's tolerance: DOP853 and RK45 (Dormand-Prince 5(4),
  the FMU's own method while not stiff) stepped directly with the step size carried over
  from the previous hold as the FMU does, and ``solve_ivp(method="DOP853")`` per hold.
  The fastest is the headline (measured here: DOP853 stepped; odeint and LSODA per hold
  took about twice as long as ``solve_ivp`` DOP853 and are not run).

At the same nominal tolerance the FMU's Dormand-Prince keeps larger steps across holds
than SciPy's and ends ~2x less accurate than SciPy's RK45; its cost is Python per step,
not the integration (the FMU's own C integration of the 10 s circle is ~0.06 s), so the
headline runs the FMU at a tenth of that tolerance (equal or better accuracy than every
SciPy run) against SciPy at the tolerance itself.

Measured here (2 shared cores): pycontrol.plant.simulate 0.2 s, fmpy.simulate_fmu 0.5 s,
the fastest SciPy path 5 s: ratios of ~20 and ~10.

Each path's max |q error| is taken against a tight reference: CasADi IDAS at rtol 1e-12,
atol 1e-14 (validated in the tests against an independent NumPy model of eqs. 3-7).

Run: ``python bench/plant.py [--repeat 3] [--quick] [--json PATH]`` (``--quick``: the first
0.5 s of the circle, one run per path, for CI; ``--json``: the results as JSON). The last line is
``plant: fmu_speedup_vs_scipy=<r> fmu_err_rad=<e> scipy_err_rad=<e>``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import _record  # noqa: E402

from pycontrol.cache import Cache  # noqa: E402
from pycontrol.plant import default_fmu, reference_simulate, simulate  # noqa: E402

PARAMS = {"D1": 8.0, "D2": 8.0, "mu1": 0.32, "mu2": 0.32}
CENTRE = (0.35, 0.15)  # [m]
RADIUS = 0.02  # [m]
DURATION = 10.0  # [s]
HOLD = 1e-3  # [s]


@dataclass
class Timing:
    """Best wall time [s] over the repeats and the max |q - q_reference| [rad]."""

    name: str
    wall: float
    error: float


def circle_commands(l1: float = 0.25, l2: float = 0.215, duration: float = DURATION) -> tuple[np.ndarray, np.ndarray]:
    """Hold instants t (N,) [s] and joint commands u (N, 2) [rad] on the circle (elbow q2 > 0),
    the first ``duration`` [s] of the 10 s turn."""
    t = np.arange(round(duration / HOLD) + 1) * HOLD
    x = CENTRE[0] + RADIUS * np.cos(0.2 * np.pi * t)
    y = CENTRE[1] + RADIUS * np.sin(0.2 * np.pi * t)
    c2 = (x ** 2 + y ** 2 - l1 ** 2 - l2 ** 2) / (2 * l1 * l2)
    q2 = np.arccos(c2)
    q1 = np.arctan2(x, y) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    fk = np.column_stack([l1 * np.sin(q1) + l2 * np.sin(q1 + q2), l1 * np.cos(q1) + l2 * np.cos(q1 + q2)])
    assert np.abs(fk - np.column_stack([x, y])).max() < 1e-12, "inverse kinematics does not invert eq. 7"
    return t, np.column_stack([q1, q2])


def numpy_rhs(p: dict):
    """f(t, x, u) of eqs. 3-7, x = (q1, q2, qd1, qd2) [rad, rad/s], returned as a NumPy array;
    the paper's model with tanh Coulomb smoothing, written here from the paper (not from the
    Modelica source). Scalar arithmetic with the 2x2 mass matrix solved by Cramer's rule: for
    4 states that is SciPy's fastest plain-Python form (9 us a call here, against 46 us for
    the same equations vectorised with np.clip and np.linalg.solve)."""
    m1, m2, l1, l2, lg1, lg2 = (p[k] for k in ("m1", "m2", "l1", "l2", "lg1", "lg2"))
    M1 = (p["k1"] ** 2 * p["JM1"] + m1 * lg1 ** 2 + m2 * (l1 ** 2 + lg2 ** 2)
          + m1 * l1 ** 2 / 3 + m2 * l2 ** 2 / 3)
    M2 = p["k2"] ** 2 * p["JM2"] + m2 * lg2 ** 2 + m2 * l2 ** 2 / 3
    a, b = m2 * l1 * lg2, m2 * lg2 ** 2 + m2 * l2 ** 2 / 3
    g1, g2 = p["Kt1"] * p["Kv1"], p["Kt2"] * p["Kv2"]
    kp1, kp2, tau_max1, tau_max2 = p["Kp1"], p["Kp2"], p["tau_max1"], p["tau_max2"]
    d1, d2, mu1, mu2, v_fric = p["D1"], p["D2"], p["mu1"], p["mu2"], p["v_fric"]

    def rhs(_t, x, u):
        q1, q2, w1, w2 = x
        tau1 = min(max(g1 * (kp1 * (u[0] - q1) - w1), -tau_max1), tau_max1)
        tau2 = min(max(g2 * (kp2 * (u[1] - q2) - w2), -tau_max2), tau_max2)
        c2, s2 = math.cos(q2), math.sin(q2)
        m11, m12 = M1 + 2 * a * c2, b + a * c2
        r1 = tau1 + 2 * a * w1 * w2 * s2 + a * w2 * w2 * s2 - d1 * w1 - mu1 * math.tanh(w1 / v_fric)
        r2 = tau2 - a * w1 * w1 * s2 - d2 * w2 - mu2 * math.tanh(w2 / v_fric)
        det = m11 * M2 - m12 * m12
        return np.array([w1, w2, (M2 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det])

    return rhs


def run_fmu(fmu_path, t, u, start, tolerance=None):
    """fmpy.simulate_fmu, Co-Simulation; tolerance None = the default experiment's."""
    import fmpy

    signal = np.zeros(t.size, dtype=[("time", float), ("u1", float), ("u2", float)])
    signal["time"], signal["u1"], signal["u2"] = t, u[:, 0], u[:, 1]
    res = fmpy.simulate_fmu(str(fmu_path), input=signal, start_values=start, stop_time=t[-1],
                            output_interval=HOLD, output=["q1", "q2"], relative_tolerance=tolerance)
    return np.column_stack([res["q1"], res["q2"]])


def run_pycontrol(t, u, start, tolerance=None):
    """The project's own Co-Simulation loop over fmpy's FMI 3.0 bindings (FMU3Slave), no fmpy
    Input/Recorder; tolerance None = the default experiment's."""
    return simulate(u, t=t, params=start, interface="CoSimulation", tolerance=tolerance).q


def run_casadi(t, u, start, tolerance):
    return reference_simulate(u, t=t, params=start, rtol=tolerance, atol=tolerance * 1e-2).q


def run_scipy_stepper(t, u, x0, rhs, tolerance, method):
    """SciPy's ``method`` (RK45 or DOP853 class) restarted per hold, first step = the previous
    hold's last proposal."""
    from scipy import integrate

    stepper = getattr(integrate, method)
    x, h = np.array(x0, dtype=float), None
    q = np.empty((t.size, 2))
    q[0] = x[:2]
    for k in range(t.size - 1):
        uk = u[k]
        solver = stepper(lambda tt, xx: rhs(tt, xx, uk), t[k], x, t[k + 1], rtol=tolerance, atol=tolerance,
                      first_step=None if h is None else min(h, t[k + 1] - t[k]))
        while solver.status == "running":
            solver.step()
        if solver.status != "finished":
            raise RuntimeError(f"{method} failed in hold {k}")
        x, h = solver.y, solver.h_abs
        q[k + 1] = x[:2]
    return q


def run_scipy_solve_ivp(t, u, x0, rhs, tolerance):
    """solve_ivp(DOP853) per hold, SciPy's default first-step selection each time."""
    from scipy.integrate import solve_ivp

    x = np.array(x0, dtype=float)
    q = np.empty((t.size, 2))
    q[0] = x[:2]
    for k in range(t.size - 1):
        sol = solve_ivp(rhs, (t[k], t[k + 1]), x, method="DOP853", args=(u[k],), rtol=tolerance,
                        atol=tolerance)
        if not sol.success:
            raise RuntimeError(sol.message)
        x = sol.y[:, -1]
        q[k + 1] = x[:2]
    return q


def best_of(repeat: int, fun, *args) -> tuple[float, np.ndarray]:
    """Best wall time of ``repeat`` runs and the output."""
    best, out = math.inf, None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fun(*args)
        best = min(best, time.perf_counter() - start)
    return best, out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs per path, best kept (default 3)")
    parser.add_argument("--quick", action="store_true",
                        help="a smoke run: the first 0.5 s of the circle, one run per path (timings not comparable)")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = parser.parse_args(argv)
    duration = 0.5 if args.quick else DURATION
    repeat = 1 if args.quick else args.repeat

    import fmpy

    from pycontrol.plant.modelica import load_model

    fmu_path = default_fmu(Cache())
    tolerance = float(fmpy.read_model_description(str(fmu_path)).defaultExperiment.tolerance)
    t, u = circle_commands(duration=duration)
    start = {**PARAMS, "q1_0": float(u[0, 0]), "q2_0": float(u[0, 1])}
    p = {**load_model().parameter_defaults, **start}
    rhs = numpy_rhs(p)
    x0 = [u[0, 0], u[0, 1], 0.0, 0.0]
    reference = reference_simulate(u, t=t, params=start).q  # rtol 1e-12, atol 1e-14

    runs = [("fmu (pycontrol.plant.simulate, CS, tol/10)", run_pycontrol, (t, u, start, tolerance / 10)),
            ("fmu (fmpy.simulate_fmu, CS, tol/10)", run_fmu, (fmu_path, t, u, start, tolerance / 10)),
            ("fmu (fmpy.simulate_fmu, CS, defaults)", run_fmu, (fmu_path, t, u, start)),
            ("casadi (IDAS)", run_casadi, (t, u, start, tolerance)),
            ("scipy (DOP853 per hold, step carried)", run_scipy_stepper,
             (t, u, x0, rhs, tolerance, "DOP853")),
            ("scipy (RK45 per hold, step carried)", run_scipy_stepper, (t, u, x0, rhs, tolerance, "RK45")),
            ("scipy (solve_ivp DOP853 per hold)", run_scipy_solve_ivp, (t, u, x0, rhs, tolerance))]
    results = []
    for name, fun, fun_args in runs:
        wall, q = best_of(repeat, fun, *fun_args)
        results.append(Timing(name, wall, float(np.abs(q - reference).max())))

    print(f"{duration:g} s of the 10 s circle, R = {RADIUS * 100:g} cm at {CENTRE} m, 1 ms holds and output, big friction; "
          f"tolerance {tolerance:g} (the FMU's default experiment) unless noted; "
          f"error = max |q - q_reference| (IDAS rtol 1e-12)")
    print(f"{'path':<40}{'wall [s]':>10}{'error [rad]':>14}")
    for r in results:
        print(f"{r.name:<46}{r.wall:>10.3f}{r.error:>14.2e}")
    fmu, via_simulate_fmu, casadi = results[0], results[1], results[3]
    scipy = min(results[4:], key=lambda r: r.wall)
    better = "yes" if fmu.error <= scipy.error else "NO"
    print(f"fmu (tol/10) vs casadi: {casadi.wall / fmu.wall:.1f}x faster; vs the fastest scipy, "
          f"{scipy.name}: {scipy.wall / fmu.wall:.1f}x faster, equal or better accuracy: {better}; "
          f"through fmpy.simulate_fmu's own loop: {scipy.wall / via_simulate_fmu.wall:.1f}x")
    print(f"plant: fmu_speedup_vs_scipy={scipy.wall / fmu.wall:.1f} fmu_err_rad={fmu.error:.2e} "
          f"scipy_err_rad={scipy.error:.2e}")
    written = _record.write("plant", {
            "duration_s": duration, "repeat": repeat, "tolerance": tolerance,
            "paths": {r.name: {"wall_s": r.wall, "error_rad": r.error} for r in results},
            "fmu_speedup_vs_scipy": scipy.wall / fmu.wall, "fmu_err_rad": fmu.error, "scipy_err_rad": scipy.error}, path=args.json, quick=args.quick)
    if written:
        print(f"wrote {written}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
