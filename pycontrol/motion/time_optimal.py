"""Minimum-time path following as a convex problem, solved with CasADi.

Given a :class:`~pycontrol.motion.phase_plane.PathProblem`, find the squared path speed
``b = sdot^2`` on its grid that traverses the path in minimum time, at rest at both ends::

    minimize    T(b) = sum_i 2 ds_i / (sqrt(b_i) + sqrt(b_{i+1}))
    subject to  lower <= alpha_i b_i + beta_i b_{i+1} <= upper   (torque, speed, ... rows)
                0 <= b <= v_s^2,  b_0 = b_N = 0

(Verscheure et al., IEEE TAC 2009, with ``a`` eliminated). ``T`` is convex and decreasing
in every ``b_i``, the constraints linear. For this structure the feasible set has a
greatest element (the pointwise maximum of two feasible profiles is feasible, as in
Pham & Pham's reachability analysis, IEEE T-RO 2018), which is the minimum-time profile;
so the default solver maximizes the linear ``sum ds_i (b_i + b_{i+1})`` with an LP
(HiGHS through ``casadi.qpsol``) and is exact. ``objective="time"`` solves the convex NLP
in ``T`` itself with Ipopt (``casadi.nlpsol``), to check that claim, and is needed for the
non-convex torque-rate limit.

The viscous and hold-ripple terms in ``sqrt(b)`` are linearized at the previous
iterate's speed; a few LPs converge (each LP is conservative where it matters).

A solution is a cache entry (:class:`pycontrol.cache.Cache`, kind ``time_laws``) keyed by
the problem's own numbers (its grid, the dynamics at every end, the limits and gains, the
solver's options and :data:`SOLVER_FORM`): a scenario's objective and training motions are
solved once, not again by every run, validation and sweep point that times the same path
under the same limits and model. ``reuse=False`` solves afresh (the benchmarks time it so).
"""

from __future__ import annotations

import hashlib
import io
import time
from dataclasses import asdict, dataclass, fields

import casadi as ca
import numpy as np

from pycontrol.cache import Cache, canonical_json, current
from pycontrol.motion import phase_plane
from pycontrol.motion.phase_plane import EndData, LimitError, PathProblem, next_margin

#: How :func:`solve` iterates: part of a cached solution's key in place of the code (change
#: it when the iteration, the rows or the margins change).
SOLVER_FORM = "b = sdot^2 LP/NLP, sqrt(b) linearized at the last iterate, next_margin, torque rate by Ipopt"


@dataclass(frozen=True)
class OptimalSolution:
    """Result of :func:`solve`.

    Attributes
    ----------
    b : (N+1,) squared path speed [m^2/s^2] on ``s``
    s : (N+1,) grid [m]
    duration : minimum traversal time [s]
    solve_time : wall time of :func:`solve` [s] (setup, all LPs/NLPs)
    iterations : LPs (or NLPs) solved for the sqrt(b) linearization
    solver : name of the CasADi plugin used
    reused : whether the solution was the cache's (``solve_time`` then the original solve's)
    """

    b: np.ndarray
    s: np.ndarray
    duration: float
    solve_time: float
    iterations: int
    solver: str
    reused: bool = False


def traversal_time(s: np.ndarray, b: np.ndarray) -> float:
    """``sum 2 ds / (sqrt(b_i) + sqrt(b_{i+1}))`` [s]; ``inf`` when two neighbours are 0."""
    root = np.sqrt(np.maximum(b, 0.0))
    pair = root[:-1] + root[1:]
    if np.any(pair <= 0):
        return float("inf")
    return float(np.sum(2 * np.diff(s) / pair))


def _sparsity(n_intervals: int, rows_per_interval: int) -> tuple[ca.Sparsity, np.ndarray, np.ndarray]:
    i = np.repeat(np.arange(n_intervals), rows_per_interval)
    row = np.arange(n_intervals * rows_per_interval)
    rows = np.concatenate([row, row])
    cols = np.concatenate([i, i + 1])
    order = np.lexsort((rows, cols))  # CasADi's column-major order
    sp = ca.Sparsity.triplet(n_intervals * rows_per_interval, n_intervals + 1, rows[order].tolist(),
                             cols[order].tolist())
    return sp, order, rows[order]


def problem_key(problem: PathProblem, **options) -> str:
    """SHA-256 (hex) of everything :func:`solve` computes from: the grid and every array of
    the three ends, the gains, the Coulomb levels, the limits, ``options``, the phase-plane
    margin constants, :data:`SOLVER_FORM` and CasADi's version (HiGHS and Ipopt come with it)."""
    h = hashlib.sha256()
    ends = (problem.left, problem.right, problem.middle)
    arrays = [problem.s, *(getattr(end, f.name) for end in ends for f in fields(EndData)),
              problem.gains["K"], problem.gains["KvKt"]]
    for array in arrays:
        array = np.ascontiguousarray(array, dtype=float)
        h.update(repr(array.shape).encode())
        h.update(array.tobytes())
    scalars = {"limits": asdict(problem.limits), "options": options, "form": SOLVER_FORM, "casadi": ca.__version__,
               "mu": [problem.model.parameters["mu1"], problem.model.parameters["mu2"]],
               "margins": [phase_plane.MARGIN_SLACK, phase_plane.MARGIN_FLOOR, phase_plane.MARGIN_CAP,
                           phase_plane.ACCELERATION_POLYGON, phase_plane.MIN_LINEARIZATION_SPEED]}
    h.update(canonical_json(scalars))
    return h.hexdigest()


def solve(problem: PathProblem, *, objective: str = "lp", max_iterations: int = 8,
          tolerance: float = 1e-6, cache: Cache | None = None, reuse: bool = True) -> OptimalSolution:
    """Minimum-time profile ``b`` for ``problem``.

    Parameters
    ----------
    objective : ``"lp"`` (default: maximize sum of b with HiGHS, exact here) or ``"time"``
        (minimize T with Ipopt).
    max_iterations : linearizations of the ``sqrt(b)`` terms at most.
    tolerance : stop when the linearization speeds move less than this [m/s] and the
        margins measured at the iterate are within those it was solved with
        (:func:`pycontrol.motion.phase_plane.next_margin`).
    cache : where solutions are kept (default :func:`pycontrol.cache.current`).
    reuse : take the cache's solution of the same problem (see the module docstring);
        False solves afresh and stores nothing.
    """
    if objective not in ("lp", "time"):
        raise LimitError(f"objective = {objective!r}: expected 'lp' or 'time'")
    options = {"objective": objective, "max_iterations": max_iterations, "tolerance": tolerance}
    if not reuse:
        return _solve(problem, **options)
    try:
        return _solve_cached(problem, cache if cache is not None else current(), **options)
    except OSError:  # no cache folder can be made here (a read-only home): solve in memory
        return _solve(problem, **options)


def _solve_cached(problem: PathProblem, cache: Cache, **options) -> OptimalSolution:
    """:func:`solve` through its entry in ``cache`` (kind ``time_laws``, :func:`problem_key`)."""
    key = problem_key(problem, **options)
    with cache.lock("time_laws", key):  # processes timing the same motion solve it once
        stored = cache.get("time_laws", key, suffix=".npz")
        if stored is not None:
            with np.load(stored, allow_pickle=False) as data:
                return OptimalSolution(b=data["b"], s=data["s"], duration=float(data["duration"]),
                                       solve_time=float(data["solve_time"]), iterations=int(data["iterations"]),
                                       solver=str(data["solver"]), reused=True)
        solution = _solve(problem, **options)
        buffer = io.BytesIO()
        np.savez(buffer, b=solution.b, s=solution.s, duration=solution.duration, solve_time=solution.solve_time,
                 iterations=solution.iterations, solver=np.str_(solution.solver))
        try:
            cache.put("time_laws", key, buffer.getvalue(), suffix=".npz",
                      record={"objective": options["objective"], "intervals": int(problem.s.size - 1),
                              "length_m": float(problem.s[-1]), "limits": asdict(problem.limits),
                              "duration_s": solution.duration})
        except OSError:  # a full or read-only cache folder: the solution stands, unstored
            pass
    return solution


def _solve(problem: PathProblem, *, objective: str, max_iterations: int, tolerance: float) -> OptimalSolution:
    """:func:`solve` without the cache."""
    start = time.perf_counter()
    n = problem.s.size
    ds = problem.ds
    cap = problem.speed_cap
    lbx, ubx = np.zeros(n), cap.copy()
    ubx[0] = ubx[-1] = 0.0
    speed = np.sqrt(cap)  # first tangent at the speed limit
    rows = problem.rows(speed)
    n_int, per = rows.alpha.shape
    sp, order, _ = _sparsity(n_int, per)
    weights = np.zeros(n)
    weights[:-1] += ds
    weights[1:] += ds
    if objective == "lp":
        solver = ca.conic("time_optimal_lp", "highs", {"a": sp, "h": ca.Sparsity(n, n)},
                          {"highs": {"output_flag": False, "presolve": "off"}, "error_on_fail": False})
        name = "highs"
    else:
        x = ca.MX.sym("b", n)
        nonzeros = ca.MX.sym("G", sp.nnz())
        root = ca.sqrt(x + 1e-12)  # smooth at rest; shifts T by < 1e-6 relative here
        nlp = {"x": x, "p": nonzeros, "f": ca.sum1(2 * ca.DM(ds) / (root[:-1] + root[1:])),
               "g": ca.mtimes(ca.MX(sp, nonzeros), x)}
        solver = ca.nlpsol("time_optimal_nlp", "ipopt", nlp,
                           {"print_time": False, "ipopt": {"print_level": 0, "tol": 1e-12, "sb": "yes"}})
        name = "ipopt"
    b = margin = None
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        values = np.concatenate([rows.alpha.ravel(), rows.beta.ravel()])[order]
        a_dm = ca.DM(sp, values)
        lba, uba = rows.lower.ravel(), rows.upper.ravel()
        if objective == "lp":
            sol = solver(g=-weights, a=a_dm, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
            status = solver.stats()["return_status"]
            if not solver.stats()["success"]:
                raise LimitError(f"no feasible timing along the path under these limits (HiGHS: {status})")
        else:
            x0 = b if b is not None else np.minimum(cap, 1e-4)
            sol = solver(x0=x0, p=values, lbg=lba, ubg=uba, lbx=lbx, ubx=ubx)
            if not solver.stats()["success"]:
                status = solver.stats()["return_status"]
                raise LimitError(f"no feasible timing along the path (Ipopt: {status})")
        b = np.clip(np.asarray(sol["x"]).ravel(), 0.0, cap)
        b[0] = b[-1] = 0.0
        new_speed = np.sqrt(b)
        moved = np.max(np.abs(new_speed - speed)) if problem.has_sqrt_terms else 0.0
        margin, honoured = next_margin(problem, b, margin)
        if honoured and moved < tolerance:
            break  # b honours the limits with the margins measured at b itself
        speed = new_speed
        rows = problem.rows(speed, margin)
    if problem.limits.torque_rate is not None:
        b, extra = _with_torque_rate(problem, b, speed, margin, cap)
        iterations += extra
        name = "highs+ipopt"
    duration = traversal_time(problem.s, b)
    if not np.isfinite(duration):
        raise LimitError("the limits admit no motion along the path: the speed is zero over a whole interval")
    return OptimalSolution(b=b, s=problem.s.copy(), duration=duration, solve_time=time.perf_counter() - start,
                           iterations=iterations, solver=name)


def _with_torque_rate(problem: PathProblem, b_start: np.ndarray, speed: np.ndarray, margin, cap: np.ndarray,
                      max_iterations: int = 4) -> tuple[np.ndarray, int]:
    """Minimum time with ``|tau(s_{i+1}) - tau(s_i)| <= tau_rate dt_i`` for every joint, the
    torque taken at the start of each interval (so a jump of the path acceleration at a node
    counts against the interval it starts), ``dt_i = 2 ds_i / (sqrt b_i + sqrt b_i+1)``.

    Non-convex (a product of the torque change and the speeds): Ipopt from the LP's profile
    without it, a local optimum; the other rows and margins as in :func:`solve`."""
    n = problem.s.size
    ds = problem.ds
    x = ca.MX.sym("b", n)
    root = ca.sqrt(x + 1e-12)
    a = (x[1:] - x[:-1]) / (2 * ca.DM(ds))
    end = problem.left
    mu = np.array([problem.model.parameters["mu1"], problem.model.parameters["mu2"]])
    limit = 2 * problem.limits.torque_rate * ds[:-1]
    rate_rows, rate_bounds = [], []
    for j in range(2):
        tau = (ca.DM(end.A[:, j]) * a + ca.DM(end.B[:, j]) * x[:-1] + ca.DM(end.V[:, j]) * root[:-1]
               + ca.DM(mu[j] * np.sign(end.dq[:, j])))
        rate_rows.append((tau[1:] - tau[:-1]) * (root[:-2] + root[1:-1]))
        rate_bounds.append(limit)
    b, iterations = b_start, 0
    for iterations in range(1, max_iterations + 1):
        rows = problem.rows(speed, margin)
        g_rows = ca.mtimes(ca.DM(_dense_rows(rows, n)), x)
        nlp = {"x": x, "f": ca.sum1(2 * ca.DM(ds) / (root[:-1] + root[1:])),
               "g": ca.vertcat(g_rows, *rate_rows)}
        solver = ca.nlpsol("time_optimal_rate", "ipopt", nlp,
                           {"print_time": False, "ipopt": {"print_level": 0, "tol": 1e-10, "sb": "yes",
                                                           "max_iter": 3000}})
        bound = np.concatenate(rate_bounds)
        sol = solver(x0=b, lbg=np.concatenate([rows.lower.ravel(), -bound]),
                     ubg=np.concatenate([rows.upper.ravel(), bound]), lbx=np.zeros(n),
                     ubx=np.concatenate([[0.0], cap[1:-1], [0.0]]))
        if not solver.stats()["success"]:
            status = solver.stats()["return_status"]
            raise LimitError(f"no timing honours torque_rate = {problem.limits.torque_rate:g} N.m/s with the "
                             f"other limits (Ipopt: {status})")
        b = np.clip(np.asarray(sol["x"]).ravel(), 0.0, cap)
        b[0] = b[-1] = 0.0
        moved = np.max(np.abs(np.sqrt(b) - speed)) if problem.has_sqrt_terms else 0.0
        margin, honoured = next_margin(problem, b, margin)
        speed = np.sqrt(b)
        if honoured and moved < 1e-6:
            break
    return b, iterations


def _dense_rows(rows, n: int):
    """The rows as a sparse (rows, n) CasADi matrix."""
    n_int, per = rows.alpha.shape
    sp, order, _ = _sparsity(n_int, per)
    return ca.DM(sp, np.concatenate([rows.alpha.ravel(), rows.beta.ravel()])[order])
