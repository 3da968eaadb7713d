"""Realizable trajectories side by side: the paper's law, the time-optimal law (CasADi LP)
and toppra, on the Fig. 7 corner path (shifted, eps_max 2 mm) and on a circle; then the
raw, paper and optimal trajectories on the plant FMU, with a plot.

Run from the repository root::

    .venv/bin/python bench/trajectory.py [--out results] [--repeats 3] [--quick] [--json PATH]

(``--quick``: one run per solver, fewer toppra grids and plant cases, for CI.)

Every law sees the same torque limits (2, 1) N.m, speed limit v_s = 0.2 m/s and nominal
model: rigid body plus Coulomb friction (toppra cannot express viscous friction, which
goes as sdot, so D = 0 for all three here). Solve times are wall times of the whole call
(path evaluation, constraints, solver), the best of ``--repeats`` warm runs each. Limit use
is measured on a 10 us time grid (and both sides of every torque jump) with the model's
exact torque, so violations between grid points show. The last line is the summary for
the corner path.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(ROOT / "bench")]  # the package, toppra_oracle, _record

import _record  # noqa: E402

from pycontrol.model.dynamics import NominalModel  # noqa: E402
from pycontrol.motion.paths import Circle  # noqa: E402
from pycontrol.motion.polylines import Polyline, RoundedPolyline  # noqa: E402
from pycontrol.motion.phase_plane import Limits  # noqa: E402
from pycontrol.motion.trajectory import (PhasePlaneLaw, Trajectory, constant_speed,  # noqa: E402
                                         limit_usage, optimal, paper)

CORNERS = [(0.35, 0.00), (0.41, 0.05), (0.28, 0.20), (0.35, 0.28)]
LIMITS = Limits(tau_max=(2.0, 1.0), speed=0.2)
MODEL = NominalModel({"D1": 0.0, "D2": 0.0})
FINE_DT = 1e-5


def best_of(repeats: int, make):
    best, out = np.inf, None
    for _ in range(repeats):
        start = time.perf_counter()
        out = make()
        best = min(best, time.perf_counter() - start)
    return out, best


def compare(name: str, path, repeats: int) -> dict:
    import toppra_oracle

    opt, t_opt = best_of(repeats, lambda: optimal(path, LIMITS, model=MODEL, reuse=False))
    pap, t_pap = best_of(repeats, lambda: paper(path, LIMITS, model=MODEL))
    grid = opt.law.s
    rows = {}
    for label, interpolation in (("toppra", True), ("toppra-colloc", False)):
        ref, t_ref = best_of(repeats, lambda: toppra_oracle.solve(path, grid, tau_max=LIMITS.tau_max,
                                                                   speed=LIMITS.speed, model=MODEL,
                                                                   interpolation=interpolation))
        rows[label] = (Trajectory(path, PhasePlaneLaw(ref.s, ref.b)), t_ref)
    rows = {"paper": (pap, t_pap), "optimal": (opt, t_opt), **rows}
    print(f"\n{name}: {type(path).__name__}, length {path.length * 1e3:.2f} mm, {grid.size} grid points "
          f"(toppra on the same grid; 'toppra' = its interpolation scheme, 'toppra-colloc' = its default)")
    print(f"  {'law':<14}{'T [s]':>10}{'solve [ms]':>12}{'max tau1':>11}{'max tau2':>11}{'max v/v_s':>11}")
    usage = {}
    for label, (traj, seconds) in rows.items():
        u = limit_usage(traj, LIMITS, model=MODEL, dt=FINE_DT)
        usage[label] = u
        flag = "  <- exceeds between grid points" if u.max_torque_ratio > 1 + 1e-6 else ""
        print(f"  {label:<14}{traj.duration:>10.5f}{seconds * 1e3:>12.1f}{u.torque_ratio[0]:>11.6f}"
              f"{u.torque_ratio[1]:>11.6f}{u.speed_ratio:>11.6f}{flag}")
    t = {k: v[0].duration for k, v in rows.items()}
    s = {k: v[1] for k, v in rows.items()}
    print(f"  ratios: T_opt/T_toppra={t['optimal'] / t['toppra']:.5f} "
          f"T_opt/T_paper={t['optimal'] / t['paper']:.5f} "
          f"solve_opt/solve_toppra={s['optimal'] / s['toppra']:.3f} "
          f"(vs toppra-colloc: T {t['optimal'] / t['toppra-colloc']:.5f}, "
          f"solve {s['optimal'] / s['toppra-colloc']:.3f})")
    return dict(T=t, solve=s, usage=usage, grid=grid)


def toppra_at_equal_accuracy(path, repeats: int, refines=(1, 2, 4, 8)) -> None:
    """toppra's torque excess between grid points shrinks with its grid: what it costs."""
    import toppra_oracle
    from pycontrol.motion.phase_plane import path_grid

    print("  toppra on finer grids (interpolation scheme):")
    for refine in refines:
        grid = path_grid(path, ds=5e-4 / refine, angle=0.01 / refine)
        ref, seconds = best_of(repeats, lambda: toppra_oracle.solve(path, grid, tau_max=LIMITS.tau_max,
                                                                     speed=LIMITS.speed, model=MODEL))
        u = limit_usage(Trajectory(path, PhasePlaneLaw(ref.s, ref.b)), LIMITS, model=MODEL, dt=FINE_DT)
        print(f"    x{refine}: {grid.size:>6} points  T {ref.duration:.5f} s  solve {seconds * 1e3:7.1f} ms  "
              f"max |tau|/tau_max - 1 = {u.max_torque_ratio - 1:+.2e}")


def plant_runs(out: Path, *, quick: bool = False) -> None:
    """Raw, paper and optimal trajectories on the plant FMU, 1 ms holds; plot of eps 2 mm."""
    from pycontrol import plant
    from pycontrol.control.controllers import NominalInverse
    from pycontrol.control.drive import drive

    objective = Polyline(CORNERS)
    feedforward = NominalModel(sign_smoothing=1e-3)  # the plant's own model (v_fric)
    print("\nplant FMU (Co-Simulation), nominal feedforward held over 1 ms, 4 samples per hold; "
          "paper/optimal planned for the 1 ms hold (command_period)")
    print(f"  {'case':<24}{'trajectory':<10}{'T [s]':>8}{'FMU tau1':>10}{'FMU tau2':>10}{'saturated':>11}"
          f"{'contour [mm]':>14}{'tracking [mm]':>15}")
    plotted = {}
    with plant.Fmu() as fmu:
        cases = (("eps 2 mm", 2e-3, (2.0, 1.0)), ("eps 0.5 mm", 5e-4, (2.0, 1.0)),
                 ("eps 2 mm, tau (1, 0.5)", 2e-3, (1.0, 0.5)))
        for case, eps, tau_max in cases[:1] if quick else cases:
            rounded = RoundedPolyline(CORNERS, eps_max=eps)
            held = Limits(tau_max=tau_max, speed=LIMITS.speed, command_period=1e-3)
            for label, traj in (("raw", constant_speed(objective, speed=LIMITS.speed)),
                                ("paper", paper(rounded, held)), ("optimal", optimal(rounded, held))):
                run = drive(NominalInverse(feedforward), traj, params={"tau_max1": tau_max[0], "tau_max2": tau_max[1]},
                            dt=1e-3, fmu=fmu, substeps=4, settle=0.05).fine
                if eps == 2e-3 and tau_max == LIMITS.tau_max:
                    plotted[label] = run
                ratio = np.abs(run.tau).max(axis=0) / np.asarray(tau_max)
                print(f"  {case:<24}{label:<10}{traj.duration:>8.4f}"
                      f"{ratio[0]:>10.5f}{ratio[1]:>10.5f}{str(bool(ratio.max() >= 1 - 1e-9)):>11}"
                      f"{objective.distance(run.xy).max() * 1e3:>14.4f}"
                      f"{traj.path.distance(run.xy).max() * 1e3:>15.6f}")
    print("  contour = distance from the objective (sharp) polyline, bound eps_max + 0.01 mm; "
          "tracking = distance from the trajectory's own (rounded) path")
    print(f"  plot: {plot(plotted, objective, out)}")


def plot(runs: dict, objective, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(13, 8))
    grid = fig.add_gridspec(2, 3)
    ax_xy = fig.add_subplot(grid[:, 0])
    zooms = [fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[0, 2])]
    ax_tau = [fig.add_subplot(grid[1, 1]), fig.add_subplot(grid[1, 2])]
    dense = objective.sample(1e-4).p
    colours = {"raw": "tab:red", "paper": "tab:blue", "optimal": "tab:green"}
    for ax in (ax_xy, *zooms):
        ax.plot(*dense.T, "k-", lw=1, label="objective")
        for label, run in runs.items():
            ax.plot(run.x, run.y, "-", color=colours[label], lw=0.8, label=f"{label} (plant)")
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    for ax, corner in zip(zooms, CORNERS[1:3]):
        ax.set_xlim(corner[0] - 0.012, corner[0] + 0.012)
        ax.set_ylim(corner[1] - 0.012, corner[1] + 0.012)
        ax.set_title(f"corner ({corner[0]}, {corner[1]}) m")
    ax_xy.legend(loc="lower left", fontsize=8)
    ax_xy.set_title("tool point, Fig. 7 corner path (shifted)")
    for j, ax in enumerate(ax_tau):
        for label, run in runs.items():  # the FMU's output at the 1 ms hold instants (ripple peaks)
            ax.plot(run.t[::4], run.tau[::4, j], color=colours[label], lw=0.7, label=label)
        limit = LIMITS.tau_max[j]
        ax.axhline(limit, color="k", ls=":", lw=0.8)
        ax.axhline(-limit, color="k", ls=":", lw=0.8)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"FMU tau{j + 1} [N.m] at the 1 ms hold instants")
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "trajectory_corner.png"
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "results"),
                        help="directory for the plot (default: results/)")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per solver, best kept (default 3)")
    parser.add_argument("--quick", action="store_true", help="a smoke run: one timed run per solver, limit use on a "
                        "0.1 ms grid, toppra refined x1 and x2 only, the plant on the eps 2 mm case only (timings not comparable)")
    parser.add_argument("--json", default=None, help="also write the corner path's results to this JSON file")
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else args.repeats
    if args.quick:  # limit use on a 0.1 ms grid instead of 10 us
        global FINE_DT
        FINE_DT = 1e-4

    corner_path = RoundedPolyline(CORNERS, eps_max=2e-3)
    optimal(corner_path, LIMITS, model=MODEL, reuse=False)  # build CasADi functions once (not timed)
    corner = compare("corner path, eps_max 2 mm", corner_path, repeats)
    toppra_at_equal_accuracy(corner_path, repeats, refines=(1, 2) if args.quick else (1, 2, 4, 8))
    full = optimal(corner_path, LIMITS)
    # the grid-converged minimum time: the time converges linearly in ds, so Richardson's
    # extrapolation from ds and ds/2 estimates its limit
    half = optimal(corner_path, LIMITS, model=MODEL, ds=2.5e-4, angle=5e-3)
    limit = 2 * half.duration - corner["T"]["optimal"]
    print(f"  grid-converged minimum time (Richardson, ds 0.5 and 0.25 mm) {limit:.5f} s: optimal "
          f"{corner['T']['optimal']:.5f} s ({corner['T']['optimal'] / limit - 1:+.3%}); with viscous friction "
          f"too (D = 0.008): {full.duration:.5f} s ({full.duration / limit - 1:+.3%})")
    compare("circle, centre (0.23, 0.20) m, radius 20 mm", Circle((0.23, 0.20), 0.02), repeats)
    plant_runs(Path(args.out), quick=args.quick)
    t, s = corner["T"], corner["solve"]
    print(f"trajectory: T_opt/T_toppra={t['optimal'] / t['toppra']:.5f} "
          f"T_opt/T_paper={t['optimal'] / t['paper']:.5f} "
          f"solve_opt/solve_toppra={s['optimal'] / s['toppra']:.3f} "
          f"max_tau_ratio={corner['usage']['optimal'].max_torque_ratio:.7f}")
    written = _record.write("trajectory", {
            "repeats": repeats, "T_s": t, "solve_s": s,
            "T_opt_over_toppra": t["optimal"] / t["toppra"], "T_opt_over_paper": t["optimal"] / t["paper"],
            "solve_opt_over_toppra": s["optimal"] / s["toppra"],
            "max_tau_ratio": corner["usage"]["optimal"].max_torque_ratio}, path=args.json, quick=args.quick)
    if written:
        print(f"wrote {written}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
