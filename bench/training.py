"""Training the Gaussian network: the paper's per-pattern backpropagation against the
batch Levenberg-Marquardt fit, side by side on the same teaching patterns.

Run from the repository root::

    .venv/bin/python bench/training.py [--epochs 200] [--patterns 2000] [--repeats 3] [--quick] [--json PATH]

(``--quick``: 800 patterns, 5 epochs, one timed run, for CI.)

Teaching patterns as the paper: the untrained GNN-FC (appendix initialization) drives the
plant FMU along Table 1's training curve (``scenarios/table1_case1.toml``); the same set of
patterns goes to both fits. Backpropagation (learning rate 0.001, random order, the
paper's own parameters, every pattern) runs until its RMS changes by less than 1e-4 per
epoch or the epoch limit; its time and loss are T_bp and L_bp. The batch fit runs with
its defaults (it thins the patterns to ``DEFAULT_MAX_PATTERNS`` per joint and stops on its
own rule): once stopped as soon as its RMS reaches L_bp (time T_batch, the median of
``--repeats`` runs; the speedup is T_bp / T_batch), once to its stopping rule (its final
loss). Loss = RMS command error on all the patterns [rad], both joints together; the run
fails if the batch fit does not reach L_bp on them. Loading (or, once per machine,
compiling) the fit's kernels and building the CasADi functions happen in an untimed
warm-up, whose time is printed. The last line is the summary.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import _record  # noqa: E402

from pycontrol.control.controllers import GnnController  # noqa: E402
from pycontrol.control.drive import drive  # noqa: E402
from pycontrol.experiment.registry import kind  # noqa: E402
from pycontrol.experiment.runner import Session  # noqa: E402
from pycontrol.experiment.scenario import load  # noqa: E402
from pycontrol.experiment.stages import start_network  # noqa: E402
from pycontrol.learning.patterns import TeachingPatterns  # noqa: E402
from pycontrol.learning.training import fit, rms_error  # noqa: E402
from pycontrol.plant import Fmu  # noqa: E402
from pycontrol.resources import scenario_dir  # noqa: E402


def _loss(network, patterns) -> float:
    return float(np.sqrt(np.mean(rms_error(network, patterns) ** 2)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=200, help="backpropagation epoch limit (default 200)")
    parser.add_argument("--patterns", type=int, default=2000, help="teaching patterns (default 2000)")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs of the batch fit to L_bp (default 3)")
    parser.add_argument("--quick", action="store_true",
                        help="a smoke run: 800 patterns (the fit needs 2 per parameter), 5 epochs, one timed run (timings not comparable)")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = parser.parse_args()
    if args.quick:
        args.patterns, args.epochs, args.repeats = 800, 5, 1

    case = load("table1_case1")
    with Fmu() as fmu:
        session = Session(case, base_dir=scenario_dir(), fmu=fmu)
        request = session.training_request(kind("gnn_fc").network)
        network = start_network(request)  # the appendix's GNN-FC for case 1
        run = drive(GnnController(network), request.trajectories[0], params=session.params, fmu=fmu,
                    dt=case.simulation.hold, hold=case.simulation.hold_rule, substeps=2)
    every = np.round(np.linspace(0, len(run.midpoints.t) - 1, args.patterns)).astype(int)
    r = run.midpoints
    patterns = TeachingPatterns(t=r.t[every], q=r.q[every], qd=r.qd[every], qdd=r.qdd[every], u=r.u[every],
                                source="untrained GNN-FC on the training curve, case 1")
    start_loss = _loss(network, patterns)
    print(f"{len(patterns)} teaching patterns, untrained loss {start_loss:.3e} rad")
    # warm-up, not timed: the fit's compiled kernels and the CasADi functions both fits use
    t0 = time.perf_counter()
    fit(network, patterns, method="backprop", max_iterations=1, max_patterns=None)
    fit(network, patterns, max_iterations=2)
    print(f"warm-up (kernels, CasADi functions): {time.perf_counter() - t0:.2f} s")

    t0 = time.perf_counter()
    bp = fit(network, patterns, method="backprop", rate=1e-3, max_iterations=args.epochs, max_patterns=None)
    t_bp = time.perf_counter() - t0
    loss_bp = _loss(bp.network, patterns)
    epochs = [j.iterations for j in bp.joints]
    print(f"backpropagation (rate 0.001):  {t_bp:8.3f} s, epochs {epochs}, loss {loss_bp:.3e} rad, "
          f"converged {[j.converged for j in bp.joints]}")

    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        reach = fit(network, patterns, target_rms=loss_bp)
        times.append(time.perf_counter() - t0)
    t_reach = float(np.median(times))
    loss_reach = _loss(reach.network, patterns)
    runs = ", ".join(f"{t:.3f}" for t in times)
    print(f"batch LM to the same loss:     {t_reach:8.3f} s (median of {runs} s), loss {loss_reach:.3e} rad, "
          f"{[j.patterns for j in reach.joints]} patterns, {[j.iterations for j in reach.joints]} evaluations")
    if not loss_reach <= loss_bp:
        raise SystemExit(f"the batch fit stopped at loss {loss_reach:.3e} rad on all patterns, above "
                         f"backpropagation's {loss_bp:.3e} rad: no speedup to report")

    t0 = time.perf_counter()
    full = fit(network, patterns)
    t_full = time.perf_counter() - t0
    loss_batch = _loss(full.network, patterns)
    print(f"batch LM to its stopping rule: {t_full:8.3f} s, loss {loss_batch:.3e} rad, "
          f"evaluations {[j.iterations for j in full.joints]}")
    print(f"training: batch_speedup={t_bp / t_reach:.3g} loss_backprop={loss_bp:.3e} "
          f"loss_batch={loss_batch:.3e}")
    written = _record.write("training", {
            "patterns": len(patterns), "epochs_limit": args.epochs,
            "t_backprop_s": t_bp, "t_batch_to_backprop_loss_s": t_reach, "t_batch_full_s": t_full,
            "batch_speedup": t_bp / t_reach, "loss_start": start_loss, "loss_backprop": loss_bp,
            "loss_batch": loss_batch}, path=args.json, quick=args.quick)
    if written:
        print(f"wrote {written}", file=sys.stderr)


if __name__ == "__main__":
    main()
