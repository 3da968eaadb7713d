"""Excitation design: training plans chosen for what the identification can learn from them.

:mod:`pycontrol.learning.identify` estimates the arm's parameters from the teaching
patterns of a training plan; how well it can depends on the motions. The information a
plan gives is ``F = J^T J``, ``J`` the identification's scaled Jacobian along the plan
(:func:`pycontrol.learning.identify.scaled_jacobian`: the command's derivatives in the free
parameters' ``theta``, both joints weighed by one over the RMS of their command beyond the
angle over the whole plan, one row per sample at ``rate``). Some directions of ``theta`` no
motion determines (the gains enter only as products, ``v_st`` only with ``mu_s``): the
figures and the design use ``F`` restricted to the *determinable directions* ``V``, those
a rich reference excitation (random circles over the whole reachable workspace) determines
(:func:`determinable_directions`).

The design (:func:`design`) chooses ``motions`` circles, each one lap timed by the
fixed-period law (centre ``c``, radius ``R``, period ``T``, a direction), to

    maximize  log det (V^T F V)

formulated symbolically in CasADi and solved by Ipopt (limited-memory Hessian) from
several seeded random starts, the best kept:

* along a circle ``p(t) = c + R (cos a(t), sin a(t))``, ``a = a0 +- 2 pi t / T``, the joint
  angles are the closed-form inverse kinematics of the arm (the branch ``0 < q2 < pi`` of
  :class:`pycontrol.model.kinematics.ArmKinematics`), ``qd`` and ``qdd`` their derivatives
  in ``t`` by CasADi's AD; the command Jacobian is ``ca.jacobian`` of the model's ``u`` in
  its parameters, scaled as identify's ``theta`` (``p_i`` for a positive parameter,
  identify's unit scale for one that is zero, the Stribeck excess); each circle is sampled
  at ``samples`` phases, each sample standing for ``rate T / samples`` samples;
* constraints: each circle inside the workspace region (a square, ``centre +- size/2``)
  widened by ``reach_beyond`` (the plan may leave the region a little where the
  identification needs ``cos q2`` to vary; :attr:`Design.beyond` says how far it went);
  inside the arm's reach (``ArmKinematics.reach``: the minimum elbow angle); the model's
  motor torque at every sample within ``(1 - margin) tau_max``; the tool speed
  ``2 pi R / T`` at most ``speed_max``; the periods within ``period`` and their sum within
  ``duration`` (the teaching time, so plans compare at equal cost);
* velocity reversals (Coulomb and Stribeck friction need them) are structural: a lap of a
  circle is periodic in joint space and not constant in either joint, so each ``qd_j``
  changes sign at least twice per lap; the start angle ``a0`` of each circle is then put
  where no joint reverses, so the sampled lap shows them (checked: :func:`check_plan`).

The result is written as a training plan (:func:`plan_toml`, in
:mod:`pycontrol.learning.excitation_plan` with the design's types), the format of
``scenarios/data/region_plan.toml``, which scenarios name with ``training.plan``.

How many of the model's coefficients (:func:`pycontrol.learning.identify.coefficients`) a
plan determines assumes a command residual: ``noise``, the RMS of the weighted residual
(relative to the command beyond the angle); a direction of singular value ``s`` is
determined when ``noise / s < identify.DETERMINED``, as in the identification.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from pycontrol.errors import ContourError
from pycontrol.learning import identify
from pycontrol.learning.excitation_plan import (FORMAT, CircleMotion, Design, DesignError, DesignOptions, Figures,
                                                 plan_toml)
from pycontrol.model.dynamics import NominalModel
from pycontrol.model.kinematics import ArmKinematics

__all__ = ["FORMAT", "STRUCTURAL_RCOND", "CircleMotion", "Design", "DesignError", "DesignOptions", "Figures",
           "beyond_region", "check_plan", "check_region", "circle_samples", "design", "determinable_directions",
           "determined_coefficients", "figures", "plan_toml"]

#: Relative singular value below which a direction of the reference excitation counts as
#: undetermined by any motion (the reference's spectrum has a gap of ten orders there).
STRUCTURAL_RCOND = 1e-10
#: Room [m] the optimization leaves on the reach and the smallest radius for the plan's rounding.
_SLACK = 1e-4


# --- the information of sampled motions --------------------------------------------------------

def _free(model: NominalModel, fixed=identify.FIXED) -> list[str]:
    return [n for n in model.names if n not in fixed]


def _reference(kinematics: ArmKinematics, count: int = 12, seed: int = 0) -> list[tuple]:
    """Random circles (centre, radius, period, direction) over the reachable workspace."""
    rng = np.random.default_rng(seed)
    r_min, r_max = kinematics.reach
    out = []
    for _ in range(count):
        radius = rng.uniform(0.01, 0.08)
        rho = rng.uniform(r_min + radius + 0.01, r_max - radius - 0.01)
        angle = rng.uniform(-2.0, 2.0)  # from the +y axis, away from q1's branch cut (-y)
        out.append(((rho * math.sin(angle), rho * math.cos(angle)), radius, rng.uniform(1.0, 10.0),
                    "ccw" if rng.random() < 0.5 else "cw"))
    return out


def circle_samples(motions, kinematics: ArmKinematics, rate: float):
    """(q, qd, qdd), each (N, 2), of circle laps ``(centre, radius, period, direction[,
    start_angle])`` (or :class:`CircleMotion`) timed by the fixed-period law, sampled at
    ``rate`` [Hz] (:meth:`pycontrol.motion.trajectory.Trajectory.sample`)."""
    from pycontrol.motion import paths, trajectory

    parts = []
    for m in motions:
        if isinstance(m, CircleMotion):
            m = (m.centre, m.radius, m.period, m.direction, m.start_angle)
        centre, radius, period, direction, *start = m
        traj = trajectory.fixed_period(paths.Circle(centre, radius, direction=direction,
                                                    start_angle=start[0] if start else 0.0),
                                       period=period, kinematics=kinematics)
        parts.append(traj.sample(1.0 / rate))
    return tuple(np.concatenate([getattr(s, k) for s in parts]) for k in ("q", "qd", "qdd"))


def _model_key(model: NominalModel) -> tuple:
    return (tuple(sorted(model.parameters.items())), model.sign_smoothing, model.modelica)


@lru_cache(maxsize=8)
def _directions(key: tuple) -> np.ndarray:
    parameters, smoothing, modelica = key
    model = NominalModel(dict(parameters), sign_smoothing=smoothing, modelica=modelica)
    kin = ArmKinematics.of(model)
    q, qd, qdd = circle_samples(_reference(kin), kin, rate=40.0)
    _, jac = identify.scaled_jacobian(model, q, qd, qdd)
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    rank = int(np.count_nonzero(s > s[0] * STRUCTURAL_RCOND))
    return vt[:rank].T.copy()


def determinable_directions(model: NominalModel) -> np.ndarray:
    """``V`` (n_free, r), orthonormal: the directions of the free parameters' ``theta``
    (identify's, :data:`identify.FIXED` excluded) that circles can determine, from a rich
    reference excitation (random circles over the reachable workspace)."""
    return _directions(_model_key(model))


def figures(model: NominalModel, q, qd, qdd, *, noise: float = 1e-3, directions: np.ndarray | None = None) -> Figures:
    """A plan's :class:`Figures` from its samples (``q, qd, qdd`` (N, 2), all its motions
    one after the other, at the rate the identification would see)."""
    names, jac = identify.scaled_jacobian(model, q, qd, qdd)
    v = determinable_directions(model) if directions is None else directions
    restricted = jac @ v
    s = np.linalg.svd(restricted, compute_uv=False)
    eigen = s ** 2
    logdet = float(np.sum(np.log(eigen))) if eigen.min() > 0 else -math.inf
    condition = float(eigen[0] / eigen[-1]) if eigen[-1] > 0 else math.inf
    # determined directions in all free parameters, as identify decides them
    _, s_all, vt = np.linalg.svd(jac, full_matrices=False)
    keep = s_all > max(s_all[0] * 1e-10, noise / identify.DETERMINED)
    determined = vt[keep]
    return Figures(logdet=logdet, condition=condition, rank=int(np.count_nonzero(s > noise / identify.DETERMINED)),
                   coefficients=tuple(determined_coefficients(model, names, determined)),
                   total=len(identify.coefficients(model)), samples=int(len(q)))


def determined_coefficients(model: NominalModel, free: list[str], directions: np.ndarray) -> list[str]:
    """The coefficients (:func:`identify.coefficients`) whose gradient in the free
    parameters' ``theta`` lies in the span of ``directions`` (rows, orthonormal), as
    identify decides it (within 1 % of the gradient's norm)."""
    f, names = identify._coefficient_function(model.sign_smoothing, model.modelica, len(model.names))
    jac = np.asarray(f(model.p)[1])
    coords = identify._Coordinates(model, free)
    grad = jac[:, coords.index] * coords.dp_dtheta(model.p)[None, :]
    out = []
    for name, g in zip(names, grad):
        norm = float(np.linalg.norm(g))
        if norm == 0:
            continue
        outside = g - directions.T @ (directions @ g) if len(directions) else g
        if np.linalg.norm(outside) <= 1e-2 * norm:
            out.append(name)
    return out


# --- the symbolic design ---------------------------------------------------------------------

def _sample_function(model: NominalModel, directions: np.ndarray) -> ca.Function:
    """``(x = (cx, cy, R, T), s, sense) -> (u - q, J1 V, J2 V, torque)`` at phase fraction
    ``s`` of a circle lap (``sense`` +1 ccw, -1 cw; start angle 0)."""
    l1, l2 = model.parameters["l1"], model.parameters["l2"]
    x = ca.SX.sym("x", 4)
    frac, sense, t = ca.SX.sym("s"), ca.SX.sym("sense"), ca.SX.sym("t")
    cx, cy, radius, period = x[0], x[1], x[2], x[3]
    angle = sense * 2 * math.pi * t / period
    px, py = cx + radius * ca.cos(angle), cy + radius * ca.sin(angle)
    r2 = px ** 2 + py ** 2
    q2 = math.pi - ca.acos((l1 ** 2 + l2 ** 2 - r2) / (2 * l1 * l2))
    q1 = ca.atan2(px, py) - ca.acos((l1 ** 2 - l2 ** 2 + r2) / (2 * l1 * ca.sqrt(r2)))
    q = ca.vertcat(q1, q2)
    qd = ca.jacobian(q, t)
    qdd = ca.jacobian(qd, t)
    p = ca.SX.sym("p", len(model.names))
    u, torque = model.symbolic(q, qd, qdd, p)[:2]
    jac = ca.jacobian(u, p)
    free = _free(model)
    coords = identify._Coordinates(model, free)
    scale = ca.DM(coords.dp_dtheta(model.p)).T
    jt = jac[:, coords.index] * ca.repmat(scale, 2, 1)
    vm = ca.DM(directions)
    outputs = [u - q, ca.mtimes(jt[0, :], vm).T, ca.mtimes(jt[1, :], vm).T, torque]
    outputs = [ca.substitute(ca.substitute(e, p, ca.DM(model.p)), t, frac * period) for e in outputs]
    return ca.Function("excitation_sample", [x, frac, sense], outputs, ["x", "s", "sense"],
                       ["e", "j1", "j2", "torque"])


def _logdet_cholesky(matrix):
    """log det of a symmetric positive definite matrix by a symbolic Cholesky factorization."""
    n = matrix.shape[0]
    low = [[None] * n for _ in range(n)]
    total = 0
    for j in range(n):
        diag = matrix[j, j] - sum(low[j][k] ** 2 for k in range(j)) if j else matrix[j, j]
        low[j][j] = ca.sqrt(diag)
        total = total + ca.log(diag)
        for i in range(j + 1, n):
            off = matrix[i, j] - sum(low[i][k] * low[j][k] for k in range(j)) if j else matrix[i, j]
            low[i][j] = off / low[j][j]
    return total


@dataclass
class _Problem:
    solver: ca.Function
    lbg: np.ndarray
    ubg: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray


def _problem(model: NominalModel, options: DesignOptions, directions: np.ndarray) -> _Problem:
    """The NLP over ``x = (cx, cy, R, T)`` per circle; its parameter: each circle's sense
    (+1 ccw, -1 cw). Formulated with a mapped sample function, expanded to SX (sparse
    exact Jacobians of the constraints, gradients by reverse AD)."""
    n, k = options.motions, options.samples
    sample = _sample_function(model, directions).map(n * k)
    x = ca.MX.sym("x", 4 * n)
    senses = ca.MX.sym("sense", n)
    columns = ca.horzcat(*[ca.repmat(x[4 * m:4 * m + 4], 1, k) for m in range(n)])
    fracs = ca.DM(np.tile(np.arange(k) / k, n)).T
    sense_row = ca.horzcat(*[ca.repmat(senses[m], 1, k) for m in range(n)])
    e, j1, j2, torque = sample(columns, fracs, sense_row)
    dt = ca.horzcat(*[ca.repmat(x[4 * m + 3] / k, 1, k) for m in range(n)])
    total = ca.sum2(dt)
    r = directions.shape[1]
    info = 0
    for j, rows in enumerate((j1, j2)):
        mean_square = ca.sum2(dt * e[j, :] ** 2) / total
        info = info + options.rate * ca.mtimes(rows * ca.repmat(dt, r, 1), rows.T) / mean_square
    objective = -_logdet_cholesky(info)
    kin = ArmKinematics.of(model)
    r_min, r_max = kin.reach
    cx0, cy0, size = options.region
    half = size / 2 + options.reach_beyond
    limit = (1 - options.margin) * np.asarray(options.tau_max)
    g, lbg, ubg = [ca.vec(torque)], [np.tile(-limit, n * k)], [np.tile(limit, n * k)]
    for m in range(n):
        cx, cy, radius, period = (x[4 * m + i] for i in range(4))
        rho = ca.sqrt(cx ** 2 + cy ** 2)
        g += [rho + radius, rho - radius, cx + radius, cx - radius, cy + radius, cy - radius,
              2 * math.pi * radius / period]
        lbg += [[-np.inf, r_min + _SLACK, -np.inf, cx0 - half, -np.inf, cy0 - half, -np.inf]]
        ubg += [[r_max - _SLACK, np.inf, cx0 + half, np.inf, cy0 + half, np.inf, options.speed_max]]
    # the rounding of the plan file (_rounded) keeps these: slack on reach, periods, teaching time
    g.append(ca.sum1(x[3::4]))
    lbg.append([-np.inf])
    ubg.append([options.duration - n * 1e-3])
    lbx = np.tile([cx0 - half, cy0 - half, options.radius_min + _SLACK, options.period[0]], n)
    ubx = np.tile([cx0 + half, cy0 + half, half, options.period[1] - 1e-3], n)
    nlp = {"x": x, "p": senses, "f": objective, "g": ca.vertcat(*g)}
    solver = ca.nlpsol("excitation", "ipopt", nlp, {
        "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
        "ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": 200, "ipopt.tol": 1e-5,
        "ipopt.acceptable_tol": 1e-3, "ipopt.acceptable_iter": 5,
        "ipopt.max_wall_time": float(options.time_limit), "error_on_fail": False, "expand": True})
    return _Problem(solver, np.concatenate([np.ravel(v) for v in lbg]), np.concatenate([np.ravel(v) for v in ubg]),
                    lbx, ubx)


def _start(options: DesignOptions, kin: ArmKinematics, rng) -> np.ndarray:
    """A random start inside the region's square and the reach, at a safe speed."""
    n = options.motions
    cx0, cy0, size = options.region
    half = size / 2 + options.reach_beyond
    r_min, r_max = kin.reach
    periods = rng.uniform(0.6, 1.0, n) * options.duration / n
    periods = np.clip(periods, options.period[0], options.period[1])
    x = []
    for m in range(n):
        for _ in range(100):
            radius = rng.uniform(options.radius_min, max(options.radius_min, min(half, 0.05)))
            radius = min(radius, 0.5 * options.speed_max * periods[m] / (2 * math.pi))
            radius = max(radius, options.radius_min)
            c = np.array([rng.uniform(cx0 - half + radius, cx0 + half - radius),
                          rng.uniform(cy0 - half + radius, cy0 + half - radius)])
            rho = float(np.hypot(*c))
            if r_min + 1e-3 < rho - radius and rho + radius < r_max - 1e-3:
                break
        else:
            raise DesignError(f"excitation design: region {options.region} (+ reach_beyond "
                              f"{options.reach_beyond:g} m) leaves no circle of radius {options.radius_min:g} m "
                              f"within the arm's reach {r_min:.4g} .. {r_max:.4g} m from the base")
        x += [c[0], c[1], radius, periods[m]]
    return np.array(x)


def check_region(options: DesignOptions, kin: ArmKinematics) -> None:
    """Refuse a region the arm cannot reach (its centre out of reach)."""
    cx, cy, _ = options.region
    rho = math.hypot(cx, cy)
    r_min, r_max = kin.reach
    if not (r_min < rho < r_max):
        raise DesignError(f"excitation design: region centre ({cx:g}, {cy:g}) m is {rho:.4g} m from the base, "
                          f"outside the arm's reach {r_min:.4g} .. {r_max:.4g} m")
    if cy < 0 and abs(cx) < options.region[2] / 2 + options.reach_beyond:
        raise DesignError(f"excitation design: region ({cx:g}, {cy:g}) m crosses the base's negative y axis, "
                          "where q1 jumps by 2 pi (ArmKinematics.inverse): choose a region away from it")


def _reversal_phases(motion: CircleMotion, kin: ArmKinematics, count: int = 2048) -> np.ndarray:
    """Phases (fraction of the lap from angle 0 of a lap with start angle 0) where qd_j
    changes sign, either joint."""
    q, qd, _ = circle_samples([CircleMotion(motion.centre, motion.radius, motion.period, motion.direction)],
                              kin, rate=count / motion.period)
    qd = qd[:count]
    out = []
    for j in range(2):
        s = np.sign(qd[:, j])
        changes = np.flatnonzero(s != np.roll(s, -1))
        out += list((changes + 0.5) / count)
    return np.sort(np.asarray(out))


def _placed(motion: CircleMotion, kin: ArmKinematics) -> CircleMotion:
    """The circle with its start angle midway in the longest stretch without a reversal."""
    phases = _reversal_phases(motion, kin)
    if len(phases) == 0:
        return motion
    gaps = np.diff(np.concatenate([phases, [phases[0] + 1.0]]))
    k = int(np.argmax(gaps))
    frac = (phases[k] + gaps[k] / 2) % 1.0
    sense = 1.0 if motion.direction == "ccw" else -1.0
    start = math.remainder(sense * 2 * math.pi * frac, 2 * math.pi)
    return CircleMotion(motion.centre, motion.radius, motion.period, motion.direction, round(start, 6))


def check_plan(model: NominalModel, motions, options: DesignOptions, *, rate: float = 1000.0) -> list[str]:
    """Problems of a designed plan along its fixed-period trajectories sampled at ``rate``
    [Hz]: torque beyond ``tau_max``, a point out of reach or beyond the widened region, a
    tool speed above the limit, fewer than 2 velocity reversals of a joint in a motion."""
    kin = ArmKinematics.of(model)
    cx0, cy0, size = options.region
    half = size / 2 + options.reach_beyond
    problems = []
    for i, m in enumerate(motions):
        where = f"motion {i}"
        extreme = np.array(m.centre) + m.radius * np.array([[1, 0], [-1, 0], [0, 1], [0, -1]])
        if np.any(np.abs(extreme - [cx0, cy0]) > half + 1e-9):
            problems.append(f"{where}: leaves the region widened by reach_beyond")
        try:
            kin.check_reachable(m.centre + m.radius * np.array(m.centre) / np.hypot(*m.centre) * np.array([[1], [-1]]))
        except ContourError as exc:
            problems.append(f"{where}: {exc}")
            continue
        if 2 * math.pi * m.radius / m.period > options.speed_max * (1 + 1e-9):
            problems.append(f"{where}: tool speed {2 * math.pi * m.radius / m.period:.4g} m/s above speed_max")
        q, qd, qdd = circle_samples([m], kin, rate)
        torque = np.abs(model.inverse(q, qd, qdd)["torque"]).max(axis=0)
        for j in range(2):
            if torque[j] > options.tau_max[j]:
                problems.append(f"{where}: joint {j + 1} torque {torque[j]:.4g} N.m above tau_max "
                                f"{options.tau_max[j]:g}")
            v = qd[:, j][qd[:, j] != 0]
            turns = int(np.count_nonzero(np.sign(v[1:]) != np.sign(v[:-1])))
            if turns < 2:
                problems.append(f"{where}: joint {j + 1} reverses {turns} time(s), needs 2")
    return problems


def beyond_region(motions, region) -> float:
    """How far [m] the circles leave the square region (largest excess over its half side)."""
    cx0, cy0, size = region
    out = 0.0
    for m in motions:
        excess = np.abs(np.asarray(m.centre) - [cx0, cy0]) + m.radius - size / 2
        out = max(out, float(excess.max()))
    return max(out, 0.0)


def design(model: NominalModel, options: DesignOptions, *, log=None) -> Design:
    """Design a training plan of circles for the identification (see the module docstring).

    Raises :class:`DesignError` when the options are impossible (a region out of reach) or
    no start meets the constraints.
    """
    clock = time.monotonic()
    kin = ArmKinematics.of(model)
    check_region(options, kin)
    directions = determinable_directions(model)
    rng = np.random.default_rng(options.seed)
    best, results = None, []
    problem = _problem(model, options, directions)
    for start in range(options.starts):
        elapsed = time.monotonic() - clock
        # a start begins only if one more, as long as the average so far, fits the budget
        if start > 0 and elapsed * (start + 1) / start > options.time_limit:
            break
        senses = tuple(1.0 if rng.random() < 0.5 else -1.0 for _ in range(options.motions))
        x0 = _start(options, kin, rng)
        sol = problem.solver(x0=x0, p=senses, lbx=problem.lbx, ubx=problem.ubx, lbg=problem.lbg, ubg=problem.ubg)
        status = problem.solver.stats().get("return_status", "?")
        x = np.asarray(sol["x"]).ravel()
        g = np.asarray(sol["g"]).ravel()
        violation = float(np.max(np.concatenate([problem.lbg - g, g - problem.ubg, [0.0]])))
        value = float(sol["f"])
        motions = tuple(CircleMotion((float(x[4 * m]), float(x[4 * m + 1])), float(x[4 * m + 2]),
                                     float(x[4 * m + 3]), "ccw" if senses[m] > 0 else "cw")
                        for m in range(options.motions))
        ok = math.isfinite(value) and violation <= 1e-6
        if ok:
            motions = tuple(_placed(_rounded(m, options.region), kin) for m in motions)
            problems = check_plan(model, motions, options)
            ok = not problems
            if problems and log:
                log(f"start {start}: {'; '.join(problems)}")
        results.append((-value if ok else None, status))
        if log:
            log(f"start {start}: {status}, log det {-value:.5g}" + ("" if ok else " (rejected)"))
        if ok and (best is None or -value > best[0]):
            best = (-value, motions)
    if best is None:
        raise DesignError(f"excitation design: no start of {len(results)} met the constraints "
                          f"({', '.join(s for _, s in results)}); widen the region, reach_beyond or tau_max")
    motions = best[1]
    q, qd, qdd = circle_samples(motions, kin, options.rate)
    return Design(motions=motions, figures=figures(model, q, qd, qdd, noise=options.noise, directions=directions),
                  beyond=beyond_region(motions, options.region), seconds=time.monotonic() - clock,
                  options=options, starts=tuple(results),
                  model={"parameters": dict(sorted(model.parameters.items())),
                         "sign_smoothing": model.sign_smoothing})


def _rounded(m: CircleMotion, region) -> CircleMotion:
    """The circle with the digits a plan file keeps (0.1 mm, 1 ms), rounded so that no
    constraint breaks (the NLP keeps :data:`_SLACK` for it): the centre towards the
    region's, the radius down, the period up."""
    def toward(value, target):
        step = (value - target) * 1e4
        return round(target + math.copysign(math.floor(abs(step) + 1e-9), step) / 1e4, 4)

    return CircleMotion((toward(m.centre[0], region[0]), toward(m.centre[1], region[1])),
                        round(math.floor(m.radius * 1e4 + 1e-9) / 1e4, 4),
                        round(math.ceil(m.period * 1e3 - 1e-9) / 1e3, 3), m.direction, m.start_angle)
