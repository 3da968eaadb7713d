"""The paper's comparison, run from the project's scenario files: Table 1, Fig. 9's
friction variants, and a plant the nominal model gets wrong.

Each case is a scenario file under ``scenarios/`` (:data:`TABLE1`, :data:`FIG9`,
:data:`MISMATCH`; their comments say what each choice is and why) run through the one
pipeline of :func:`pycontrol.experiment.runner.run_scenario`: the GNN-FC (5 inputs, 10 units) and
GNN-NFC (4 inputs, 8 units) networks are initialized by the appendix, trained on the
plant along the training curve, and every controller drives the plant along the 2 cm
circle from the same start with the same hold rule. This module adds what the paper
compares: E_fc, E_nfc and their ratio beside Table 1's numbers, the goal checks, and one
report (:meth:`Table1Report.write`; ``pycontrol table1 --json PATH`` runs and writes it).

Variants beyond the paper (``variants=True``, each reported beside the paper's form):
a residual network on top of the nominal inverse dynamics (``gnn_residual``), the exact
``sgn`` in the friction input (``gnn_fc_exact_sgn``) and all parameters
fitted at once (``gnn_fc_cholesky``); see :func:`pycontrol.experiment.runner.train_networks`.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pycontrol.errors import ContourError
from pycontrol.experiment import registry
from pycontrol.experiment.registry import VARIANTS, label
from pycontrol.experiment.runner import ScenarioResult, run_scenario

#: Table 1 case -> scenario file stem.
TABLE1 = {"case1": "table1_case1", "case2": "table1_case2", "case3": "table1_case3"}
#: Fig. 9's friction variants (scenario file stems).
FIG9 = ("fig9_mixed", "fig9_coulomb", "fig9_viscous")
#: The mismatched plant (scenario file stem).
MISMATCH = "mismatch"
#: The paper's Table 1 (V_max [rad/s], E_fc and E_nfc [mm], their ratio).
PAPER_TABLE1 = {
    "case1": {"v_max": 0.072, "e_fc_mm": 0.0211, "e_nfc_mm": 0.0213, "ratio": 1.010},
    "case2": {"v_max": 0.072, "e_fc_mm": 0.0401, "e_nfc_mm": 0.5540, "ratio": 13.82},
    "case3": {"v_max": 0.720, "e_fc_mm": 0.0473, "e_nfc_mm": 0.1154, "ratio": 2.440},
}
#: Our goal per case: E_fc at most this fraction of the paper's, ratio at least the paper's.
GOAL_FRACTION = 0.1
#: Mismatch goal: GNN-FC's Cartesian E_rms at most this fraction of the nominal inverse's.
MISMATCH_GOAL = 0.1
PARTS = ("table1", "fig9", "mismatch")


class Table1Error(ContourError):
    """The comparison cannot be run as asked."""


@dataclass
class CaseResult:
    """One case: its key, the scenario run and the paper's numbers (None beyond Table 1)."""

    key: str
    result: ScenarioResult
    paper: dict | None = None
    #: the files of this case's outputs already written (by :func:`run_all` with ``out``).
    written: list[Path] = field(default_factory=list)

    def _e(self, name: str) -> float:
        return self.result.e_rms_cart_mm(name)

    @property
    def e_fc_mm(self) -> float:
        """GNN-FC's Cartesian E_rms [mm]."""
        return self._e("gnn_fc")

    @property
    def e_nfc_mm(self) -> float:
        """GNN-NFC's Cartesian E_rms [mm]."""
        return self._e("gnn_nfc")

    @property
    def ratio(self) -> float:
        """E_nfc / E_fc: what the friction input buys."""
        return self.e_nfc_mm / self.e_fc_mm

    @property
    def v_max(self) -> float:
        """The test trajectory's largest joint speed [rad/s] (Table 1's V_max)."""
        return float(np.abs(next(iter(self.result.controllers.values())).run.desired.qd).max())

    def goal(self) -> dict | None:
        """Goal checks against the paper (None when the case is not in Table 1)."""
        if self.paper is None:
            return None
        limit = GOAL_FRACTION * self.paper["e_fc_mm"]
        return {"e_fc_limit_mm": limit, "e_fc_met": self.e_fc_mm <= limit,
                "ratio_min": self.paper["ratio"], "ratio_met": self.ratio >= self.paper["ratio"]}

    def to_dict(self) -> dict:
        summary = self.result.summary()
        return {"scenario": summary["scenario"], "description": summary["description"],
                "v_max": self.v_max, "e_fc_mm": self.e_fc_mm, "e_nfc_mm": self.e_nfc_mm, "ratio": self.ratio,
                "paper": self.paper, "goal": self.goal(), "controllers": summary["controllers"],
                "training": summary["training"]}


@dataclass
class Table1Report:
    """Table 1, Fig. 9 and the mismatch case."""

    table1: list[CaseResult]
    fig9: list[CaseResult]
    mismatch: CaseResult | None
    seconds: float

    def mismatch_gain(self) -> float | None:
        """Nominal inverse E_rms / GNN-FC E_rms on the mismatched plant."""
        if self.mismatch is None:
            return None
        return self.mismatch._e("nominal") / self.mismatch.e_fc_mm

    def to_dict(self) -> dict:
        """The contents of the JSON report (no wall times: deterministic)."""
        out = {case.key: case.to_dict() for case in self.table1}
        out["fig9"] = {case.key: case.to_dict() for case in self.fig9}
        if self.mismatch is not None:
            gain = self.mismatch_gain()
            goal = {"nominal_over_fc_min": 1 / MISMATCH_GOAL, "met": gain >= 1 / MISMATCH_GOAL}
            out["mismatch"] = {**self.mismatch.to_dict(), "nominal_over_fc": gain, "goal": goal}
        return out

    def text(self) -> str:
        """The human-readable report (what the command prints)."""
        lines = ["Table 1: Cartesian E_rms [mm] on the 2 cm circle (the paper's formula with (x, y) "
                 "in place of (q1, q2))",
                 f"goal: E_fc <= {GOAL_FRACTION:g} x the paper's, E_nfc/E_fc >= the paper's", ""]
        head = (f"{'':8s}{'V_max':>7s}{'D':>8s}{'mu':>8s} | {'paper E_fc':>10s}{'E_nfc':>8s}{'ratio':>7s} | "
                f"{'ours E_fc':>10s}{'E_nfc':>10s}{'ratio':>9s} | goal")
        lines += [head, "-" * len(head)]
        for r in self.table1:
            p, g = r.paper, r.goal()
            plant = r.result.scenario.plant.parameters
            lines.append(f"{r.key:8s}{r.v_max:7.3f}{plant.get('D1', 0.0):8.3f}{plant.get('mu1', 0.0):8.4f} | "
                         f"{p['e_fc_mm']:10.4f}{p['e_nfc_mm']:8.4f}{p['ratio']:7.3f} | "
                         f"{r.e_fc_mm:10.2e}{r.e_nfc_mm:10.2e}{r.ratio:9.3g} | "
                         f"{'met' if g['e_fc_met'] and g['ratio_met'] else 'NOT MET'}")
        lines.append("(V_max: the circle's largest joint speed [rad/s]; D [N.m.s/rad], mu [N.m] of the plant)")
        for group, title in ((self.table1, "Table 1"), (self.fig9, "Fig. 9"),
                             ([self.mismatch] if self.mismatch else [], "Learning must matter")):
            for r in group:
                lines += ["", f"{title} - {r.key}: {r.result.scenario.description}", _controller_table(r)]
                if r is self.mismatch:
                    gain = self.mismatch_gain()
                    lines.append(f"nominal inverse / GNN-FC = {gain:.3g} (goal >= {1 / MISMATCH_GOAL:g}: "
                                 f"{'met' if gain >= 1 / MISMATCH_GOAL else 'NOT MET'})")
        lines += ["", f"total {self.seconds:.0f} s"]
        return "\n".join(lines)

    def write(self, json_path: str | Path) -> list[Path]:
        """Write the JSON and the text report, and each case's scenario outputs (summary,
        CSV, plots, networks) into ``<key>/`` beside the JSON unless :func:`run_all` wrote
        them there already; returns the paths."""
        json_path = Path(json_path)
        folder = json_path.parent
        folder.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(self.to_dict(), indent=1, sort_keys=True) + "\n")
        text_path = folder / (json_path.stem + ".txt")
        text_path.write_text(self.text() + "\n")
        written = [json_path, text_path]
        for r in self.table1 + self.fig9 + ([self.mismatch] if self.mismatch else []):
            there = folder / r.key
            done = r.written and all(p.resolve().is_relative_to(there.resolve()) for p in r.written)
            written += r.written if done else r.result.write(there)
        return written


def _controller_table(r: CaseResult) -> str:
    head = (f"  {'controller':44s}{'E_rms cart [mm]':>16s}{'E_rms joint [rad]':>19s}"
            f"{'max contour [mm]':>18s}{'max|tau|/tau_max':>18s}")
    rows = [head]
    for name, c in r.result.controllers.items():
        if not c.ok:
            rows.append(f"  {label(name):44s}failed: {c.error}")
            continue
        m = c.metrics
        rows.append(f"  {label(name):44s}{m.e_rms_cart_mm:16.3e}{m.e_rms_joint_rad:19.3e}"
                    f"{m.contour_err_max_mm:18.3e}{max(m.torque_use):18.3f}")
    return "\n".join(rows)


def cases(parts=PARTS, keys=None) -> dict[str, list[str]]:
    """part -> case keys to run; ``keys`` (if given) selects cases within ``parts``."""
    unknown = sorted(set(parts) - set(PARTS))
    if unknown:
        raise Table1Error(f"unknown part(s) {unknown}: expected some of {list(PARTS)}")
    groups = {"table1": list(TABLE1), "fig9": list(FIG9), "mismatch": [MISMATCH]}
    if keys is not None:
        known = [k for group in groups.values() for k in group]
        wrong = sorted(set(keys) - set(known))
        if wrong:
            raise Table1Error(f"unknown case(s) {wrong}: expected some of {known}")
        groups = {part: [k for k in group if k in keys] for part, group in groups.items()}
    return {part: (group if part in parts else []) for part, group in groups.items()}


def _case(key: str, sc, *, folder: Path, fmu, cache, paper: dict | None, out: Path | None) -> CaseResult:
    """Run one case (and write its outputs into ``out/<key>/``); a worker's task."""
    result = CaseResult(key, run_scenario(sc, base_dir=folder, fmu=fmu, cache=cache), paper)
    if out is not None:
        result.written = result.result.write(out / key)
    return result


def _one_thread_each() -> None:
    """A worker's start: BLAS and OpenMP on one thread, as many workers as cores (more
    BLAS threads than cores spin against each other and cost CPU)."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)


def _stage(key: str, sc, name: str, *, folder: Path, fmu, cache) -> str | None:
    """Compute controller ``name``'s network (its ILC table for ``ilc``) of case ``key``
    into ``cache``; a worker's task, ahead of the case that uses it. Returns None, or the
    message of a stage the toolkit refuses: nothing is cached then, and the case meets the
    same error and records it for that controller, the others going on."""
    from pycontrol import plant
    from pycontrol.experiment.runner import Session

    with plant.Fmu(fmu) as owner:
        session = Session(sc, base_dir=folder, fmu=owner, cache=cache)
        try:
            session.ilc() if registry.kind(name).repeats else session.network(name)
        except ContourError as exc:
            return str(exc)
    return None


def _stages(loaded: dict, order: list[str], *, folder: Path, fmu, cache) -> list[tuple[str, str]]:
    """The ``(case, controller)`` stages to compute ahead of the cases, each cache entry
    once (case 1 and case 3 share their trainings) and only those not yet cached: the
    ILC trials first (the longest), then the trainings case by case in ``order``."""
    from pycontrol import plant
    from pycontrol.experiment.runner import Session

    ilc, trainings, seen = [], [], set()
    with plant.Fmu(fmu) as owner:
        for key in order:
            session = Session(loaded[key], base_dir=folder, fmu=owner, cache=cache)
            entries = [("networks", name, request.key()) for name, request in session.training_requests().items()]
            if any(registry.kind(name).repeats for name in loaded[key].controllers.compare):
                entries.append(("ilc", "ilc", session.ilc_key()))
            for kind, name, entry in entries:
                if (kind, entry) not in seen and not cache.holds_json(kind, entry):
                    (ilc if kind == "ilc" else trainings).append((key, name))
                seen.add((kind, entry))
    return ilc + trainings


def default_jobs() -> int:
    """Worker processes for :func:`run_all`: the cores this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def run_all(*, scenario_dir: str | Path | None = None, fmu=None, cache=None, parts=PARTS, keys=None,
            variants: bool = True, log=None, out: str | Path | None = None, jobs: int = 1) -> Table1Report:
    """Run Table 1's three cases, Fig. 9's friction variants and the mismatch case.

    Parameters
    ----------
    scenario_dir : folder holding the scenario files (default: the shipped ones,
        :func:`pycontrol.resources.scenario_dir`).
    fmu : an open :class:`pycontrol.plant.Fmu` or a path (default FMU, built if missing).
    cache : a :class:`pycontrol.cache.Cache` for trained networks, or None.
    parts : which of ``"table1"``, ``"fig9"``, ``"mismatch"`` to run.
    keys : if given, only the cases with these keys (e.g. ``("case3",)``) within ``parts``.
    variants : add :data:`VARIANTS` to the Table 1 and mismatch cases.
    log : callable taking one progress line (e.g. ``print``), or None.
    out : folder to write each case's outputs into, ``out/<key>/``, as soon as it is done
        (nothing is lost when a later case fails), or None.
    jobs : worker processes (:func:`default_jobs` is the machine's cores); 1 runs every case
        in this process. With a cache, the workers first compute the stages the cases will
        ask it for (every ILC table and training not yet cached, :func:`_stages`: the
        mismatch case alone is half the work, its seven stages independent of each other),
        then run the cases, longest first, each finding its stages in the cache; without one,
        they run whole cases. Processes that need the same entry compute it once (the
        cache's lock), so with a cache the results are the same bits whatever ``jobs`` is.
        The workers are spawned (fresh interpreters): a script that asks for ``jobs > 1``
        calls this under ``if __name__ == "__main__":``.
    """
    from pycontrol import plant
    from pycontrol.experiment import scenario

    from pycontrol.resources import scenario_dir as shipped

    if not (isinstance(jobs, int) and jobs >= 1):
        raise Table1Error(f"jobs = {jobs!r}: must be an integer >= 1")
    plan = cases(parts, keys)
    folder = shipped() if scenario_dir is None else Path(scenario_dir)
    loaded = {key: scenario.load(folder / f"{TABLE1.get(key, key)}.toml")
              for group in plan.values() for key in group}  # every file validated before any run
    out = None if out is None else Path(out)
    with_variants = set(plan["table1"]) | set(plan["mismatch"]) if variants else set()
    for key in with_variants:
        sc = loaded[key]
        compare = [*sc.controllers.compare, *(v for v in VARIANTS if v not in sc.controllers.compare)]
        loaded[key] = sc.model_copy(update={"controllers": sc.controllers.model_copy(update={"compare": compare})})
    # longest first: the mismatch case with its ILC and variants, then case 1, which
    # compiles the kernels the others share, then case 2
    order = sorted(loaded, key=lambda k: (k != MISMATCH, k != "case1", k != "case2"))
    start = time.perf_counter()
    done: dict[str, CaseResult] = {}

    def finished(result: CaseResult, when: str) -> None:
        from pycontrol.learning.training import unconverged

        done[result.key] = result
        if log:  # one line a case, with the fits that stopped before converging
            fits = result.result.training
            stopped = [name for name, rounds in fits.items() if unconverged(rounds)]
            note = (f"; {len(stopped)} of {len(fits)} network fits stopped before converging: {', '.join(stopped)} "
                    "(-v or summary.json's training for details)") if stopped else ""
            log(f"{result.key}: E_fc {result.e_fc_mm:.3e} mm, E_nfc {result.e_nfc_mm:.3e} mm ({when}{note})")

    if jobs == 1 or len(order) == 1:
        owner = fmu if isinstance(fmu, plant.Fmu) else plant.Fmu(fmu)
        try:
            for key in order:
                began = time.perf_counter()
                finished(_case(key, loaded[key], folder=folder, fmu=owner, cache=cache, paper=PAPER_TABLE1.get(key),
                               out=out), f"{time.perf_counter() - began:.0f} s")
        finally:
            if owner is not fmu:
                owner.close()
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        path = fmu.path if isinstance(fmu, plant.Fmu) else fmu
        stages = [] if cache is None else _stages(loaded, order, folder=folder, fmu=path, cache=cache)
        # spawn: a fresh interpreter per worker (CasADi and the FMU's library are not fork-safe)
        with ProcessPoolExecutor(max_workers=min(jobs, len(stages) + len(order)),
                                 mp_context=multiprocessing.get_context("spawn"),
                                 initializer=_one_thread_each) as pool:
            ahead = [pool.submit(_stage, key, loaded[key], name, folder=folder, fmu=path, cache=cache)
                     for key, name in stages]  # handed out first: the cases then find them cached
            submitted = {pool.submit(_case, key, loaded[key], folder=folder, fmu=path, cache=cache,
                                     paper=PAPER_TABLE1.get(key), out=out): key for key in order}
            for future in as_completed(submitted):
                finished(future.result(), f"done at {time.perf_counter() - start:.0f} s")
            for future in ahead:
                future.result()  # refusals are the cases' to record (above); this raises bugs
    return Table1Report(table1=[done[k] for k in plan["table1"]], fig9=[done[k] for k in plan["fig9"]],
                        mismatch=done[plan["mismatch"][0]] if plan["mismatch"] else None,
                        seconds=time.perf_counter() - start)
