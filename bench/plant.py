"""Wall time and accuracy of three ways to simulate the plant on the paper's 10 s test circle.

The circle (eq. 20: R = 2 cm, one turn in 10 s, centre (0.35, 0.15) m, inside the
workspace) is turned into joint commands by inverse kinematics (checked against eq. 7),
sampled every 1 ms and held (the plant's input semantics); the arm starts at rest on the
circle. Big friction (D = 8, mu = 0.32, Table 1 case 2). Output every 1 ms, 10 001 points.

Paths, timed side by side in this one run (best of ``--repeat`` warm runs each):

* ``fmu``: the FMU's Co-Simulation through ``fmpy.simulate_fmu``, one ``fmi3DoStep`` per hold,
  at its defaults (tolerance from the default experiment, 1e-11) and at a tenth of that;
* ``casadi``: the Modelica model's CasADi form in CasADi's IDAS (``pycontrol.plant.
  reference_simulate`` at the FMU's tolerance, atol 1e-2 of it), piecewise-constant
  controls on the grid;
* ``scipy``: SciPy's RK45 (Dormand-Prince 5(4), the method the FMU's embedded integrator
  uses while not stiff) on a NumPy right-hand side of eqs. 3-7 written here, restarted at
  every hold (the correct use with held inputs: no step may cross a command change), at the
  FMU's tolerance, with the step size carried over from the previous hold as the FMU does.
  ``solve_ivp`` per hold (SciPy picks the first step each time) is timed as well.

At the same nominal tolerance the FMU's integrator keeps larger steps across holds than
SciPy's and ends ~2x less accurate; its cost is fmpy's per-step Python overhead, not the
integration, so the headline compares the FMU at a tenth of that tolerance (equal or better
accuracy than SciPy's) with SciPy at the tolerance itself; the FMU at its defaults is shown too.

Each path's max |q error| is taken against a tight reference: CasADi IDAS at rtol 1e-12,
atol 1e-14 (validated in the tests against an independent NumPy model of eqs. 3-7).

Run: ``python bench/plant.py``. The last line is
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

from pycontrol.plant import ensure_fmu, reference_simulate  # noqa: E402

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


def circle_commands(l1: float = 0.25, l2: float = 0.215) -> tuple[np.ndarray, np.ndarray]:
    """Hold instants t (N,) [s] and joint commands u (N, 2) [rad] on the circle (elbow q2 > 0)."""
    t = np.arange(round(DURATION / HOLD) + 1) * HOLD
    x = CENTRE[0] + RADIUS * np.cos(0.2 * np.pi * t)
    y = CENTRE[1] + RADIUS * np.sin(0.2 * np.pi * t)
    c2 = (x ** 2 + y ** 2 - l1 ** 2 - l2 ** 2) / (2 * l1 * l2)
    q2 = np.arccos(c2)
    q1 = np.arctan2(x, y) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    fk = np.column_stack([l1 * np.sin(q1) + l2 * np.sin(q1 + q2), l1 * np.cos(q1) + l2 * np.cos(q1 + q2)])
    assert np.abs(fk - np.column_stack([x, y])).max() < 1e-12, "inverse kinematics does not invert eq. 7"
    return t, np.column_stack([q1, q2])


def numpy_rhs(p: dict):
    """f(t, x, u) of eqs. 3-7 in NumPy, x = (q1, q2, qd1, qd2); paper's model, tanh Coulomb."""
    m1, m2, l1, l2, lg1, lg2 = (p[k] for k in ("m1", "m2", "l1", "l2", "lg1", "lg2"))
    M1 = (p["k1"] ** 2 * p["JM1"] + m1 * lg1 ** 2 + m2 * (l1 ** 2 + lg2 ** 2)
          + m1 * l1 ** 2 / 3 + m2 * l2 ** 2 / 3)
    M2 = p["k2"] ** 2 * p["JM2"] + m2 * lg2 ** 2 + m2 * l2 ** 2 / 3
    a, b = m2 * l1 * lg2, m2 * lg2 ** 2 + m2 * l2 ** 2 / 3
    gain = np.array([p["Kt1"] * p["Kv1"], p["Kt2"] * p["Kv2"]])
    kp = np.array([p["Kp1"], p["Kp2"]])
    tau_max = np.array([p["tau_max1"], p["tau_max2"]])
    damping, coulomb = np.array([p["D1"], p["D2"]]), np.array([p["mu1"], p["mu2"]])
    v_fric = p["v_fric"]

    def rhs(_t, x, u):
        q, qd = x[:2], x[2:]
        tau = np.clip(gain * (kp * (u - q) - qd), -tau_max, tau_max)
        c2, s2 = math.cos(q[1]), math.sin(q[1])
        mass = np.array([[M1 + 2 * a * c2, b + a * c2], [b + a * c2, M2]])
        velocity = np.array([-2 * a * qd[0] * qd[1] * s2 - a * qd[1] ** 2 * s2, a * qd[0] ** 2 * s2])
        qdd = np.linalg.solve(mass, tau - velocity - damping * qd - coulomb * np.tanh(qd / v_fric))
        return np.concatenate([qd, qdd])

    return rhs


def run_fmu(fmu_path, t, u, start, tolerance=None):
    """fmpy.simulate_fmu, Co-Simulation; tolerance None = the default experiment's."""
    import fmpy

    signal = np.zeros(t.size, dtype=[("time", float), ("u1", float), ("u2", float)])
    signal["time"], signal["u1"], signal["u2"] = t, u[:, 0], u[:, 1]
    res = fmpy.simulate_fmu(str(fmu_path), input=signal, start_values=start, stop_time=t[-1],
                            output_interval=HOLD, output=["q1", "q2"], relative_tolerance=tolerance)
    return np.column_stack([res["q1"], res["q2"]])


def run_casadi(t, u, start, tolerance):
    return reference_simulate(u, t=t, params=start, rtol=tolerance, atol=tolerance * 1e-2).q


def run_scipy_stepper(t, u, x0, rhs, tolerance):
    """RK45 restarted per hold, first step = the previous hold's last proposal."""
    from scipy.integrate import RK45

    x, h = np.array(x0, dtype=float), None
    q = np.empty((t.size, 2))
    q[0] = x[:2]
    for k in range(t.size - 1):
        uk = u[k]
        solver = RK45(lambda tt, xx: rhs(tt, xx, uk), t[k], x, t[k + 1], rtol=tolerance, atol=tolerance,
                      first_step=None if h is None else min(h, t[k + 1] - t[k]))
        while solver.status == "running":
            solver.step()
        if solver.status != "finished":
            raise RuntimeError(f"RK45 failed in hold {k}")
        x, h = solver.y, solver.h_abs
        q[k + 1] = x[:2]
    return q


def run_scipy_solve_ivp(t, u, x0, rhs, tolerance):
    """solve_ivp(RK45) per hold, SciPy's default first-step selection each time."""
    from scipy.integrate import solve_ivp

    x = np.array(x0, dtype=float)
    q = np.empty((t.size, 2))
    q[0] = x[:2]
    for k in range(t.size - 1):
        sol = solve_ivp(rhs, (t[k], t[k + 1]), x, method="RK45", args=(u[k],), rtol=tolerance, atol=tolerance)
        if not sol.success:
            raise RuntimeError(sol.message)
        x = sol.y[:, -1]
        q[k + 1] = x[:2]
    return q


def best_of(repeat: int, fun, *args) -> tuple[float, np.ndarray]:
    """Best wall time of up to ``repeat`` runs (runs past 5 s are not repeated) and the output."""
    best, out = math.inf, None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fun(*args)
        best = min(best, time.perf_counter() - start)
        if best > 5.0:
            break
    return best, out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=3,
                        help="runs per path, best kept; paths slower than 5 s run once (default 3)")
    args = parser.parse_args(argv)

    import fmpy

    from pycontrol.modelica import load_model

    fmu_path = ensure_fmu()
    tolerance = float(fmpy.read_model_description(str(fmu_path)).defaultExperiment.tolerance)
    t, u = circle_commands()
    start = {**PARAMS, "q1_0": float(u[0, 0]), "q2_0": float(u[0, 1])}
    p = {**load_model().parameter_defaults, **start}
    rhs = numpy_rhs(p)
    x0 = [u[0, 0], u[0, 1], 0.0, 0.0]
    reference = reference_simulate(u, t=t, params=start).q  # rtol 1e-12, atol 1e-14

    runs = [("fmu (fmpy.simulate_fmu, CS, tol/10)", run_fmu, (fmu_path, t, u, start, tolerance / 10)),
            ("fmu (fmpy.simulate_fmu, CS, defaults)", run_fmu, (fmu_path, t, u, start)),
            ("casadi (IDAS)", run_casadi, (t, u, start, tolerance)),
            ("scipy (RK45 per hold, step carried)", run_scipy_stepper, (t, u, x0, rhs, tolerance)),
            ("scipy (solve_ivp RK45 per hold)", run_scipy_solve_ivp, (t, u, x0, rhs, tolerance))]
    results = []
    for name, fun, fun_args in runs:
        wall, q = best_of(args.repeat, fun, *fun_args)
        results.append(Timing(name, wall, float(np.abs(q - reference).max())))

    print(f"10 s circle, R = {RADIUS * 100:g} cm at {CENTRE} m, 1 ms holds and output, big friction; "
          f"tolerance {tolerance:g} (the FMU's default experiment) unless noted; "
          f"error = max |q - q_reference| (IDAS rtol 1e-12)")
    print(f"{'path':<40}{'wall [s]':>10}{'error [rad]':>14}")
    for r in results:
        print(f"{r.name:<40}{r.wall:>10.3f}{r.error:>14.2e}")
    fmu, casadi, scipy = results[0], results[2], results[3]
    print(f"fmu (tol/10) vs casadi: {casadi.wall / fmu.wall:.1f}x faster; "
          f"equal or better accuracy than scipy: {'yes' if fmu.error <= scipy.error else 'NO'}")
    print(f"plant: fmu_speedup_vs_scipy={scipy.wall / fmu.wall:.1f} fmu_err_rad={fmu.error:.2e} "
          f"scipy_err_rad={scipy.error:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
