"""Output-error identification: the model simulated under the logged commands and fitted
to the measured angles (the simulation error).

Equation error ([pycontrol.learning.identify][pycontrol.learning.identify]) fits the command ``u(q, qd, qdd; p)``
to angles filtered and differentiated twice; noise in those regressors biases it
(errors-in-variables: the second derivative multiplies noise by ``(2 pi f)^2``). Here the
angles are not differentiated at all. The model derived from the Modelica package is
integrated under the logged, held commands and its angles are compared with the
measured ones:

* The forward dynamics come from the derived inverse: below saturation the command is
  affine in the acceleration, ``u = a(q, qd; p) + B(q; p) qdd``, so
  ``qdd = B^-1 (u - a)`` (checked symbolically when the model is built).
* Integration: classical Runge-Kutta, at least ``SUBSTEPS`` steps per hold of the
  command (the command of row k held over ``[t_k, t_k+1)``), more where the model is
  stiff: the regularized Coulomb friction ``mu tanh(qd / v_fric)`` is a damping of
  ``mu / v_fric`` at a velocity reversal (480 N.m.s/rad for 0.48 N.m at 1e-3 rad/s), and
  the step is chosen so that ``dt |lambda| <= STIFFNESS_STEP`` there
  ([substeps][pycontrol.learning.output_error.substeps]).
* Multiple shooting: each log is cut into segments of ``SEGMENT`` seconds; each
  segment's initial state (``q``, ``qd``) is estimated together with the parameters, so an
  error in the parameters cannot accumulate along a long log, and the cost stays linear
  in the samples. The part of a log after its last whole segment is left out.
* The fit: Levenberg-Marquardt on the weighted angle residual (each joint over its own
  noise level), in additive coordinates (each parameter over its start's magnitude,
  bounded by the declared ranges: a logarithmic one stalls the fit at its barrier near
  zero; a parameter left at a bound is said), the segments' states eliminated block
  by block (Schur complement), so a
  step costs one simulation with sensitivities, linear in the samples. The per-step
  sensitivities (``d x_k / d (x_0, p)``) are propagated in the compiled kernel
  (CasADi ``mapaccum``, [pycontrol.kernels][pycontrol.kernels]).
* The start: the equation-error estimate on the same logs (at most
  ``START_PATTERNS`` of their patterns).
* What the data determine, the base set, the coefficients and their standard errors:
  as in [pycontrol.learning.identify][pycontrol.learning.identify], from the reduced information matrix
  ``J^T (I - P_x) J`` (the segments' states projected out) and the residual's own level.
* Trust: the noise level of each joint is estimated from the data (the fourth
  difference of the angles, robustly: a smooth motion sampled at 1 kHz has none), and
  the fit's residual is judged against it
  ([trust_lines][pycontrol.learning.output_error.trust_lines]). A segment is used up to
  its first sample where a joint saturates (the logged torque, else the torque the servo
  demands under the nominal gains), the rest left out and counted: there the command does
  not determine the motion.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass, replace
from functools import lru_cache

import casadi as ca
import numpy as np

from pycontrol.learning.identify import (FIXED, ITERATION_RCOND, IdentificationError, IdentifiedModel,
                                         _Coordinates, _determined_coefficients, _held_reasons, data_digest)
from pycontrol.model.dynamics import NominalModel

#: A direction of ``theta`` counts as left free by the data (an exact symmetry of the model,
#: such as the torque scale against the gains) when its singular value is below this
#: fraction of the largest: the singular values come from the eigenvalues of the
#: information matrix ``J^T J``, which resolve about 1e-16 of the largest, so 1e-8 of the
#: largest singular value, and below it a direction is rounding. Every other direction is
#: estimated: unlike equation error, none is held for noise (the residual here is the noise
#: itself, and holding a direction the data inform at a nominal value that may be 50 % off
#: biases every coefficient it enters: plant A's coupling inertias 1.7 % off at 1e-6 rad
#: when directions with a standard error above 100 % were held, within 0.3 % when
#: estimated). The standard errors say how well each parameter is known.
NULL_DIRECTION = 1e-7
#: A base parameter whose relative standard error is above this is named in the trust
#: lines as left uncertain by the noise.
UNCERTAIN = 0.5
#: [s] length of a shooting segment.
SEGMENT = 0.2
#: Runge-Kutta steps per hold of the command, at least.
SUBSTEPS = 2
#: A hold is integrated with the fine steps when a joint's speed comes within this many
#: ``v_fric`` of zero over it (its speed at the hold's start extrapolated over
#: ``LOOK_AHEAD`` holds with its acceleration there): the regularized Coulomb
#: friction's slope ``sech^2(qd / v_fric)`` has fallen to 1.8e-4 of its peak at 5 ``v_fric``.
REVERSAL_ZONE = 5.0
#: Holds over which a joint's speed is extrapolated to tell whether it nears the zone (2: a
#: margin for the acceleration changing within the hold).
LOOK_AHEAD = 2.0
#: Largest ``dt |lambda|`` of a Runge-Kutta step, ``lambda`` the stiffest eigenvalue of the
#: forward dynamics (at rest, where the regularized Coulomb friction is steepest): RK4 is
#: stable to 2.78; a quarter of that keeps the velocity reversals accurate while the fit
#: moves the friction (a step that diverges anyway is retried with twice the steps).
STIFFNESS_STEP = 0.7
#: The fine steps per hold are rounded up to a multiple of this: plants and logs that need
#: nearly as many share one compiled kernel (a compile costs seconds; a few more steps near
#: the reversals cost less).
STEP_GRID = 8
#: How the segment kernels are built: part of their cache key (change it when the
#: construction below changes).
KERNEL_FORM = ("rk4 substeps, fine near reversals (conditional on the extrapolated speed), affine-in-qdd forward "
               "dynamics, sensitivities (x0, p) by recursion, mapaccum")
#: [rad] smallest noise level a joint is weighed by: below it the integrator's error
#: (Runge-Kutta at 2 steps per 1 ms hold) and the log's decimal rounding are the noise.
NOISE_FLOOR = 1e-9
#: A joint whose residual RMS is within this factor of its noise level "explains the
#: logs to the noise level".
EXPLAINED = 1.5
#: Margin below the torque limit at which the demanded torque counts as saturated (it is
#: computed from filtered velocities and the model's gains: an estimate).
SATURATION_MARGIN = 0.03
#: A fit stops when an iteration lowers the cost (the residual weighed by the noise: a
#: chi-square) by less than this: 0.01 of a unit is a tenth of a standard error along the
#: step, well inside what the data determine.
SETTLED = 0.01
#: A segment is used up to its first sample at a torque limit when that leaves at least this
#: many samples (the servo loop's time constant, 1 / Kp = 40 ms, is 40 of them at 1 kHz).
MIN_SAMPLES = 40
#: Segments per kernel call (the Jacobians of one call in memory at a time: about 20 MB).
CHUNK = 100
#: The equation-error start of output error uses at most about this many of the logs'
#: patterns (every k-th: a start needs only to be near; a 10-minute log's 600,000 would
#: cost as much as the output-error fit).
START_PATTERNS = 30000
#: Segments the first fit uses at most (spread evenly over the logs; 30 s of 1 kHz
#: samples), before every segment is fitted from its estimate.
FIRST_SEGMENTS = 150
#: Levenberg-Marquardt iterations at most, per fit.
ITERATIONS = 40
#: Iterations of a pass of the first fit, after which the integration's substeps are
#: checked against the estimate's stiffness (passes go on until one converges).
PASS = 10


@dataclass(frozen=True)
class AngleLog:
    """Measured angles under held commands: what output error is fitted to.

    Attributes
    ----------
    t : numpy.ndarray
        (N,) [s] sample times, uniform step ``h``.
    u : numpy.ndarray
        (N, 2) [rad] command of row k, held over ``[t_k, t_k+1)``.
    q : numpy.ndarray
        (N, 2) [rad] measured angles at ``t_k``.
    h : float
        [s] the step.
    tau : numpy.ndarray or None
        (N, 2) [N.m] logged motor torques (NaN for a joint the log lacks), or None.
    name : str
        What the log is (a file name), for messages.
    """

    t: np.ndarray
    u: np.ndarray
    q: np.ndarray
    h: float
    tau: np.ndarray | None = None
    name: str = ""

    @classmethod
    def from_samples(cls, samples) -> "AngleLog":
        """From a log's [LogSamples][pycontrol.learning.logs.LogSamples]."""
        tau = samples.tau
        torque = None
        if any(x is not None for x in tau):
            torque = np.column_stack([x if x is not None else np.full(len(samples.t), np.nan) for x in tau])
        return cls(t=samples.t, u=samples.u, q=samples.q, h=samples.h, tau=torque, name=samples.path.name)


def noise_level(q: np.ndarray) -> np.ndarray:
    """Per joint the standard deviation of the angles' noise (2,) [rad], from their fourth
    difference (white noise of std s gives std ``sqrt(70) s`` there; a smooth motion
    sampled finely gives almost nothing), robustly (the median absolute deviation).

    Parameters
    ----------
    q : numpy.ndarray
        (N, 2) [rad] angles on a uniform grid, N >= 5.
    """
    d4 = np.diff(np.asarray(q, float), n=4, axis=0)
    mad = np.median(np.abs(d4 - np.median(d4, axis=0)), axis=0)
    return 1.4826 * mad / math.sqrt(70.0)


@lru_cache(maxsize=8)
def _forward_jacobian(smoothing: float, modelica: str | None) -> ca.Function:
    """``(q (2), p) -> d(qd, qdd)/d(q, qd)`` (4, 4) of the forward dynamics at rest."""
    model = NominalModel(sign_smoothing=smoothing, modelica=modelica)
    q, qd, p, u = ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("p", len(model.names)), ca.SX.sym("u", 2)
    xdot = _forward(model, q, qd, u, p)
    jac = ca.jacobian(xdot, ca.vertcat(q, qd))
    return ca.Function("forward_jacobian", [q, p], [ca.substitute(jac, ca.vertcat(qd, u), ca.vertcat(ca.SX.zeros(2), q))])


def substeps(model: NominalModel, q: np.ndarray, h: float) -> int:
    """Runge-Kutta steps per hold ``h`` [s] for ``model`` along the angles ``q`` (N, 2):
    ``SUBSTEPS``, or, where the stiffest eigenvalue of the forward dynamics at rest at up
    to 50 of the angles asks for more (``dt |lambda| <= STIFFNESS_STEP``), that many
    rounded up to a multiple of ``STEP_GRID``."""
    f = _forward_jacobian(model.sign_smoothing, model.modelica)
    rows = np.asarray(q, float)[np.linspace(0, len(q) - 1, min(50, len(q))).astype(int)]
    stiffest = max(float(np.abs(np.linalg.eigvals(np.asarray(f(row, model.p)))).max()) for row in rows)
    needed = int(math.ceil(h * stiffest / STIFFNESS_STEP))
    return SUBSTEPS if needed <= SUBSTEPS else STEP_GRID * math.ceil(needed / STEP_GRID)


def _forward(model: NominalModel, q, qd, u, p):
    """``(qd, qdd)`` of the forward dynamics below saturation, SX: ``qdd = B^-1 (u - a)``."""
    qdd = ca.SX.sym("qdd", 2)
    command = model.symbolic(q, qd, qdd, p)[0]
    b = ca.jacobian(command, qdd)
    if ca.depends_on(b, qdd):
        raise IdentificationError("output error needs a model whose command is affine in the acceleration "
                                  "(the servo law below saturation); this package's is not")
    a = ca.substitute(command, qdd, ca.SX.zeros(2))
    det = b[0, 0] * b[1, 1] - b[0, 1] * b[1, 0]
    rhs = u - a
    acc = ca.vertcat(b[1, 1] * rhs[0] - b[0, 1] * rhs[1], b[0, 0] * rhs[1] - b[1, 0] * rhs[0]) / det
    return ca.vertcat(qd, acc)


@lru_cache(maxsize=8)
def _step_functions(smoothing: float, modelica: str | None, h: float, substeps: int, length: int):
    """(simulate, linearize): CasADi functions of one segment of ``length`` holds.

    ``simulate(x0 (4), U (2, length), p) -> Y (2, length + 1)`` the angles at the hold
    instants; ``linearize`` also returns ``dY/dx0 (2 (length + 1), 4)`` and
    ``dY/dp (2 (length + 1), n_p)`` (rows: sample-major, joint-minor)."""
    model = NominalModel(sign_smoothing=smoothing, modelica=modelica)
    n_p = len(model.names)
    q, qd, p, u = (ca.SX.sym(n, k) for n, k in (("q", 2), ("qd", 2), ("p", n_p), ("u", 2)))
    f = ca.Function("forward", [ca.vertcat(q, qd), u, p], [_forward(model, q, qd, u, p)])
    def rk4(dt: float, tag: str):
        """One Runge-Kutta step of ``dt``: the state's, and the state's with its sensitivities
        S = dx/d(x0, p) (4, 4 + n_p) carried along (S+ = Fx S + [0 Fp])."""
        xs = ca.SX.sym("x", 4)
        k1 = f(xs, u, p)
        k2 = f(xs + dt / 2 * k1, u, p)
        k3 = f(xs + dt / 2 * k2, u, p)
        k4 = f(xs + dt * k3, u, p)
        xe = xs + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        s = ca.SX.sym("S", 4, 4 + n_p)
        s_next = ca.jacobian(xe, xs) @ s + ca.horzcat(ca.SX.zeros(4, 4), ca.jacobian(xe, p))
        z = ca.vertcat(xs, ca.vec(s))
        return (ca.Function(f"rk4_{tag}", [xs, u, p], [xe]),
                ca.Function(f"rk4_sensitivity_{tag}", [z, u, p], [ca.vertcat(xe, ca.vec(s_next))]))

    # one hold: the substeps in a loop (the generated code's size does not grow with them);
    # the fine ones only near a velocity reversal, where the regularized Coulomb friction is
    # stiff (a joint's speed within REVERSAL_ZONE v_fric of zero over the hold, extrapolated
    # from its start), elsewhere SUBSTEPS
    coarse = min(SUBSTEPS, substeps)
    kinds = [(coarse, rk4(h / coarse, "coarse"))]
    if substeps > coarse and smoothing > 0:
        kinds.append((substeps, rk4(h / substeps, "fine")))
    holds = []
    for k, (name, size) in enumerate((("hold", 4), ("hold_sensitivity", 4 * (5 + n_p)))):
        zi, ui, pi = ca.MX.sym("z", size), ca.MX.sym("u", 2), ca.MX.sym("p", n_p)
        cases = []
        for steps, functions in kinds:
            inner = functions[k].mapaccum(f"{name}_{steps}", steps)(zi, ca.repmat(ui, 1, steps),
                                                                    ca.repmat(pi, 1, steps))
            cases.append(ca.Function(f"{name}_{steps}_steps", [zi, ui, pi], [inner[:, -1]]))
        if len(cases) == 1:
            holds.append(cases[0])
            continue
        speed = zi[2:4]
        later = speed + LOOK_AHEAD * h * f(zi[:4], ui, pi)[2:4]
        zone = REVERSAL_ZONE * smoothing
        crossing = ca.logic_and(ca.fmin(speed, later) < zone, ca.fmax(speed, later) > -zone)
        near = ca.logic_or(crossing[0], crossing[1])
        chosen = ca.Function.conditional(f"{name}_by_speed", [cases[0]], cases[1])
        holds.append(ca.Function(name, [zi, ui, pi], [chosen(near, zi, ui, pi)]))
    step, augmented = holds
    tag = hashlib.sha256(f"{smoothing!r}|{modelica}|{h!r}|{substeps}|{length}".encode()).hexdigest()[:12]

    x0, us, pp = ca.MX.sym("x0", 4), ca.MX.sym("U", 2, length), ca.MX.sym("p", n_p)
    states = step.mapaccum("steps", length)(x0, us, ca.repmat(pp, 1, length))
    simulate = ca.Function(f"oe_simulate_{tag}", [x0, us, pp], [ca.horzcat(x0[:2], states[:2, :])])
    z0 = ca.vertcat(x0, ca.vec(ca.horzcat(ca.MX.eye(4), ca.MX.zeros(4, n_p))))
    zs = augmented.mapaccum("sensitivity_steps", length)(z0, us, ca.repmat(pp, 1, length))
    ys = ca.horzcat(x0[:2], zs[:2, :])
    # S's rows 0, 1 (the angles) of every step: vec(S) is column-major, 4 rows per column
    sens = [ca.horzcat(ca.MX.eye(2), ca.MX.zeros(2, 2 + n_p))]
    for k in range(length):
        sk = ca.reshape(zs[4:, k], 4, 4 + n_p)
        sens.append(sk[:2, :])
    jac = ca.vertcat(*sens)
    linearize = ca.Function(f"oe_linearize_{tag}", [x0, us, pp],
                            [ys, ca.densify(jac[:, :4]), ca.densify(jac[:, 4:])])
    return simulate, linearize, tag


@lru_cache(maxsize=8)
def _kernels(smoothing: float, modelica: str | None, h: float, substeps: int, length: int):
    """The compiled (simulate, linearize) of ``_step_functions``."""
    from pycontrol.kernels import compiled
    from pycontrol.model.dynamics import source_digest

    tag = hashlib.sha256(f"{smoothing!r}|{modelica}|{h!r}|{substeps}|{length}".encode()).hexdigest()[:12]
    names = [f"oe_simulate_{tag}", f"oe_linearize_{tag}"]
    made_from = {"output_error": KERNEL_FORM, "model": source_digest(modelica), "smoothing": smoothing, "h": h,
                 "substeps": substeps, "length": length, "casadi": ca.__version__}
    functions = compiled(lambda: list(_step_functions(smoothing, modelica, h, substeps, length)[:2]),
                         stem=f"output_error_{tag}", made_from=made_from, names=names)
    return functions[names[0]], functions[names[1]]


@dataclass
class _Segments:
    """The shooting segments of several logs: their commands, measured angles, weights."""

    u: np.ndarray       # (S, L, 2)
    q: np.ndarray       # (S, L + 1, 2)
    t0: np.ndarray      # (S,) start time of each segment [s]
    log: np.ndarray     # (S,) index of the log
    start: np.ndarray   # (S,) first row in its log
    used: np.ndarray    # (S, L + 1) 1.0 for a sample the fit uses, 0.0 for one after a saturation

    def __len__(self) -> int:
        return len(self.t0)

    def select(self, mask) -> "_Segments":
        return _Segments(self.u[mask], self.q[mask], self.t0[mask], self.log[mask], self.start[mask], self.used[mask])


def _segments(logs: list[AngleLog], length: int) -> _Segments:
    us, qs, t0, which, start = [], [], [], [], []
    for i, log in enumerate(logs):
        for s in range((len(log.t) - 1) // length):
            a = s * length
            us.append(log.u[a:a + length])
            qs.append(log.q[a:a + length + 1])
            t0.append(log.t[a])
            which.append(i)
            start.append(a)
    if not us:
        raise IdentificationError(f"output error: no log is longer than one segment ({length} samples)")
    return _Segments(np.array(us), np.array(qs), np.array(t0), np.array(which), np.array(start),
                     np.ones((len(us), length + 1)))


def _initial_states(segments: _Segments, h: float) -> np.ndarray:
    """(S, 4) each segment's starting angles and velocities, from a cubic fit to its first
    samples (at most 40)."""
    n = min(40, segments.q.shape[1])
    tau = np.arange(n) * h
    vander = np.vander(tau, 4, increasing=True)
    pinv = np.linalg.pinv(vander)  # (4, n)
    coef = np.einsum("cn,snj->scj", pinv, segments.q[:, :n, :])
    return np.concatenate([coef[:, 0, :], coef[:, 1, :]], axis=1)


@dataclass
class _Normal:
    """The linearized residual at one point, reduced to what a Gauss-Newton step needs
    (the Jacobians themselves are not kept: memory stays that of a chunk of segments).

    Attributes
    ----------
    r : numpy.ndarray
        (S, M) the weighted residual, M = 2 (L + 1).
    hxx : numpy.ndarray
        (S, 4, 4) per segment ``Jx^T Jx`` (its initial state's block).
    hxp : numpy.ndarray
        (S, 4, n) per segment ``Jx^T Jtheta``.
    gx : numpy.ndarray
        (S, 4) per segment ``Jx^T r``.
    hpp : numpy.ndarray
        (n, n) ``Jtheta^T Jtheta`` over every segment.
    gp : numpy.ndarray
        (n,) ``Jtheta^T r`` over every segment.
    """

    r: np.ndarray
    hxx: np.ndarray
    hxp: np.ndarray
    gx: np.ndarray
    hpp: np.ndarray
    gp: np.ndarray

    @property
    def cost(self) -> float:
        return float(np.sum(self.r ** 2))

    def reduced(self, damping: float):
        """The states eliminated (Schur complement) with Levenberg-Marquardt ``damping`` on
        their blocks: (information (n, n), gradient (n,), Hxx^-1 (S, 4, 4))."""
        hxx = self.hxx + damping * np.einsum("sii->si", self.hxx)[:, :, None] * np.eye(4)[None]
        if not np.all(np.isfinite(hxx)) or np.any(np.linalg.cond(hxx) > 1e14):
            raise _Diverged()
        inv = np.linalg.inv(hxx)
        a = inv @ self.hxp                                   # Hxx^-1 Hxp (S, 4, n)
        information = self.hpp - np.einsum("sik,sil->kl", self.hxp, a)
        gradient = self.gp - np.einsum("sil,si->l", a, self.gx)
        return information, gradient, inv


class _Problem:
    """The weighted angle residual of the segments and its linearization: the segment
    kernels mapped over ``CHUNK`` segments at a time, on as many threads as this
    process has cores (CasADi ``map``, ``"thread"``)."""

    def __init__(self, model: NominalModel, segments: _Segments, h: float, weights: np.ndarray, steps: int):
        count, length = segments.u.shape[:2]
        self._kernels = _kernels(model.sign_smoothing, model.modelica, h, steps, length)
        self._threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
        self._maps: dict = {}
        self.model, self.segments, self.weights = model, segments, np.asarray(weights, float)
        self.n_p = len(model.names)
        self.length = length
        self.chunks = [slice(a, min(a + CHUNK, count)) for a in range(0, count, CHUNK)]
        # per segment and residual row: the joint's weight, 0 after a saturation
        self._w = np.repeat(segments.used, 2, axis=1) * np.tile(self.weights, length + 1)[None, :]   # (S, M)
        self._wq = segments.used[:, :, None] * self.weights                                          # (S, L + 1, 2)

    def _call(self, which: int, x0, u, p, outputs):
        """Kernel ``which`` (0 simulate, 1 linearize) over ``len(x0)`` segments."""
        key = (which, len(x0))
        if key not in self._maps:  # the parameters (input 2) shared by every segment, not repeated
            f = self._kernels[which]
            mapped = f.map(f"{f.name()}_{len(x0)}", "thread", len(x0), [2], [],
                           {"max_num_threads": min(self._threads, len(x0))})
            self._maps[key] = mapped.buffer()   # (making one allocates the map's work)
        buf, trigger = self._maps[key]
        buf.set_arg(0, memoryview(np.ascontiguousarray(x0)))   # (c, 4): the map's (4, c)
        buf.set_arg(1, memoryview(np.ascontiguousarray(u)))    # (c, L, 2): the map's (2, c L)
        buf.set_arg(2, memoryview(np.ascontiguousarray(p, float)))
        for i, out in enumerate(outputs):
            buf.set_res(i, memoryview(out))
        trigger()

    def residual(self, p: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """(S, L + 1, 2) the weighted residual ``w_j (q_sim - q_measured)``."""
        y = np.empty_like(self.segments.q)   # (S, L + 1, 2): the map's (2, (L + 1) S)
        for c in self.chunks:
            self._call(0, x0[c], self.segments.u[c], p, [y[c]])
        return (y - self.segments.q) * self._wq

    def normal(self, p: np.ndarray, x0: np.ndarray, coords: _Coordinates | None = None) -> _Normal:
        """The residual and its normal equations at ``p``, ``x0``, the parameters' columns
        those of ``coords``' free ones (none: the states' blocks alone)."""
        count, m = len(self.segments), 2 * (self.length + 1)
        index = [] if coords is None else coords.index
        scale = np.zeros(0) if coords is None else coords.dp_dtheta(p)
        n = len(index)
        r = np.empty((count, m))
        hxx, hxp, gx = np.empty((count, 4, 4)), np.empty((count, 4, n)), np.empty((count, 4))
        hpp, gp = np.zeros((n, n)), np.zeros(n)
        for c in self.chunks:
            size = c.stop - c.start
            y = np.empty((size, self.length + 1, 2))
            dx = np.empty((size, 4, m))          # the map's (m, 4 c), column-major
            dp = np.empty((size, self.n_p, m))   # the map's (m, n_p c), column-major
            self._call(1, x0[c], self.segments.u[c], p, [y, dx, dp])
            rc = ((y - self.segments.q[c]) * self._wq[c]).reshape(size, m)
            w = self._w[c][:, None, :]
            jx = dx * w
            jt = dp[:, index, :] * scale[None, :, None] * w
            r[c] = rc
            hxx[c] = jx @ jx.transpose(0, 2, 1)
            hxp[c] = jx @ jt.transpose(0, 2, 1)
            gx[c] = (jx @ rc[:, :, None])[:, :, 0]
            hpp += (jt @ jt.transpose(0, 2, 1)).sum(axis=0)
            gp += (jt @ rc[:, :, None])[:, :, 0].sum(axis=0)
        if not (np.all(np.isfinite(hxx)) and np.all(np.isfinite(hpp))):
            raise _Diverged()
        return _Normal(r, hxx, hxp, gx, hpp, gp)


def _passes(model: NominalModel, segments: _Segments, h: float, weights: np.ndarray, coords: _Coordinates,
            theta: np.ndarray, x0: np.ndarray, steps: int, *, states: bool = True):
    """The fit of every free parameter (minimum-norm steps: not along the directions the data
    leave free) in passes of ``PASS`` iterations, until one converges at an estimate
    that asks for no finer integration than the pass had (a stiffer friction: too coarse a
    step bends the cost). ``states``: fit the segments' states at the start first.

    Returns
    -------
    tuple
        (theta, x0, Runge-Kutta steps per hold, the last pass's ``_Fitted``).
    """
    for _ in range(12):
        problem = _Problem(model, segments, h, weights, steps)
        try:
            if states:
                x0 = _fit_states(problem, coords.p(theta), x0)
            fitted = _fit(problem, coords, theta, x0, truncate=True, iterations=PASS)
        except _Diverged:
            steps, states = steps * 2, True
            continue
        theta, x0 = fitted.theta, fitted.x0
        estimate = NominalModel(dict(zip(model.names, coords.p(theta))), sign_smoothing=model.sign_smoothing,
                                modelica=model.modelica)
        needed = substeps(estimate, segments.q.reshape(-1, 2), h)
        if needed > steps:
            steps, states = needed, True
        elif fitted.converged:
            break
    return theta, x0, steps, fitted


def _fit_states(problem: _Problem, p: np.ndarray, x0: np.ndarray, iterations: int = 4) -> np.ndarray:
    """The segments' initial states (S, 4) fitted at the parameters ``p`` (Gauss-Newton,
    each segment on its own): a start for the joint fit that does not begin with the
    states' error in the parameters."""
    for _ in range(iterations):
        normal = problem.normal(p, x0)
        x0 = x0 - np.linalg.solve(normal.hxx, normal.gx[:, :, None])[:, :, 0]
    return x0


class _Diverged(Exception):
    """The integration diverged (too few Runge-Kutta steps for the model's stiffness)."""


def _fit(problem: _Problem, coords: _Coordinates, theta: np.ndarray, x0: np.ndarray, *, truncate: bool,
         iterations: int = ITERATIONS):
    """Levenberg-Marquardt over ``theta`` and the segments' states (eliminated per
    segment), at most ``iterations``."""
    damping = 1e-4
    low, high = coords.theta_bounds()
    theta = np.clip(theta, low, high)
    normal = problem.normal(coords.p(theta), x0, coords)
    cost = normal.cost
    converged = False
    for _ in range(iterations):
        improved = False
        for _ in range(12):
            hred, gred, inv = normal.reduced(damping)
            hdamped = hred + damping * np.diag(np.diag(normal.hpp))
            rcond = ITERATION_RCOND if truncate else 1e-7
            step = _min_norm_step(hdamped, gred, rcond)
            # a parameter at a bound the step would cross is held there for this step
            # (an active set), the others stepped without it
            held = ((theta <= low + 1e-12) & (step < 0)) | ((theta >= high - 1e-12) & (step > 0))
            if held.any():
                step = np.zeros_like(step)
                step[~held] = _min_norm_step(hdamped[np.ix_(~held, ~held)], gred[~held], rcond)
            step = np.clip(theta + step, low, high) - theta
            dx0 = -np.einsum("sik,sk->si", inv, normal.gx + normal.hxp @ step)
            trial_theta, trial_x0 = theta + step, x0 + dx0
            trial_cost = float(np.sum(problem.residual(coords.p(trial_theta), trial_x0) ** 2))
            if np.isfinite(trial_cost) and trial_cost < cost:
                theta, x0, improved = trial_theta, trial_x0, True
                damping = max(damping / 10, 1e-12)
                break
            damping *= 10
        if not improved:
            converged = True
            break
        decrease = cost - trial_cost
        normal = problem.normal(coords.p(theta), x0, coords)
        cost = normal.cost
        if decrease <= SETTLED:
            converged = True
            break
    return _Fitted(theta, x0, normal.reduced(0.0)[0], cost, normal.r, converged)


@dataclass
class _Fitted:
    """Where a ``_fit`` ended.

    Attributes
    ----------
    theta : numpy.ndarray
        (n,) the coordinates.
    x0 : numpy.ndarray
        (S, 4) the segments' initial states.
    information : numpy.ndarray
        (n, n) the reduced information matrix ``J^T (I - P_x) J`` (the states projected out).
    cost : float
        The weighted residual's sum of squares.
    r : numpy.ndarray
        (S, M) the weighted residual.
    converged : bool
        Whether it stopped for a settled cost or a step no trial improved on (not for the
        iteration limit).
    """

    theta: np.ndarray
    x0: np.ndarray
    information: np.ndarray
    cost: float
    r: np.ndarray
    converged: bool


def _min_norm_step(h: np.ndarray, g: np.ndarray, rcond: float) -> np.ndarray:
    """The Gauss-Newton step ``-h^+ g`` over the eigen-directions of ``h`` above
    ``rcond^2`` of its largest (minimum-norm: no step along the directions the data leave
    free, such as the scale of the torques against the gains)."""
    eigenvalues, vectors = np.linalg.eigh(h)
    keep = eigenvalues > eigenvalues[-1] * rcond ** 2
    return -(vectors[:, keep] @ ((vectors[:, keep].T @ g) / eigenvalues[keep]))


def _eig_desc(h: np.ndarray):
    """Singular values and right singular vectors (rows) of the Jacobian behind the
    information matrix ``h``, largest first."""
    eigenvalues, vectors = np.linalg.eigh(h)
    order = np.argsort(eigenvalues)[::-1]
    return np.sqrt(np.maximum(eigenvalues[order], 0.0)), vectors[:, order].T


@dataclass(frozen=True)
class Fit:
    """An output-error identification and what it says about the data.

    Attributes
    ----------
    model : IdentifiedModel
        The artifact (``method`` "output_error"; the trust lines in its ``trust``).
    noise : numpy.ndarray
        (2,) [rad] the angles' noise level estimated from the logs.
    residual_rms : numpy.ndarray
        (2,) [rad] RMS of the simulated minus the measured angles at the estimate.
    worst_time : list
        Per joint ``(log name, t [s])`` of the largest residual.
    left_out : dict
        What was left out: ``saturated`` samples, ``tail`` samples after the last segment.
    """

    model: IdentifiedModel
    noise: np.ndarray
    residual_rms: np.ndarray
    worst_time: list
    left_out: dict


def trust_lines(noise, residual_rms, worst_time, left_out: dict, uncertain: list[str],
                bounded: list[str] = ()) -> list[str]:
    """What to trust the identification for, in words: the noise level, the residual
    against it, what was left out and why.

    Parameters
    ----------
    noise, residual_rms : array_like
        (2,) [rad] per joint.
    worst_time : list
        Per joint (log name, t [s]) of the largest residual.
    left_out : dict
        Counts of samples left out: ``saturated``, ``tail``.
    uncertain : list of str
        Parameters whose standard error at this noise level is above ``UNCERTAIN`` of
        their value.
    bounded : list of str
        Base parameters the fit left at a bound of their declared ranges, with their values.
    """
    lines = ["noise level of the angles (from the data): "
             + ", ".join(f"joint {j + 1} {noise[j]:.2g} rad" for j in range(2))]
    for j in range(2):
        level = max(float(noise[j]), NOISE_FLOOR)
        ratio = float(residual_rms[j]) / level
        if ratio <= EXPLAINED:
            lines.append(f"joint {j + 1}: residual {residual_rms[j]:.2g} rad, {ratio:.2g}x the noise: the model "
                         "explains the logs to the noise level")
        else:
            name, t = worst_time[j]
            lines.append(f"joint {j + 1}: residual {residual_rms[j]:.2g} rad, {ratio:.3g}x the noise, largest at "
                         f"t = {t:.3f} s of {name}: the model lacks something there")
    if left_out.get("saturated"):
        lines.append(f"left out {left_out['saturated']} samples at or after a joint's torque reaching its limit "
                     f"within their segment ({left_out.get('saturation_source', 'the model torque at the estimate')}): "
                     "there the command does not determine the motion")
    if left_out.get("tail"):
        lines.append(f"left out {left_out['tail']} samples at the logs' ends (after the last whole "
                     f"{SEGMENT:g} s segment)")
    if uncertain:
        lines.append(f"estimated, but left uncertain by the noise (standard error above {UNCERTAIN:.0%} of the "
                     f"value): {', '.join(uncertain)}; the coefficients they enter carry that in their errors, and a "
                     "longer or livelier log determines them")
    if bounded:
        lines.append(f"held at a bound of the declared range (the data pull beyond it): {', '.join(bounded)}; "
                     "near a true value at the bound (no Stribeck excess: mu_s = 0) that is noise, otherwise the "
                     "model lacks something the parameter stands in for")
    return lines


def identify_output_error(model: NominalModel, logs: list[AngleLog], *, start: IdentifiedModel | None = None,
                          tau_max=None, fixed=FIXED, patterns=None, metadata: dict | None = None) -> Fit:
    """Estimate ``model``'s parameters by the simulation error of the logs (see the module
    docstring). BLAS runs on one thread (products of about 20 columns).

    Parameters
    ----------
    model : NominalModel
        The start's model (the nominal one); its parameters not in ``fixed`` are estimated.
    logs : list of AngleLog
        The logs, one parameter set for all; the same step ``h`` each.
    start : IdentifiedModel, optional
        The equation-error estimate to start from (default: the nominal parameters).
    tau_max : array_like, optional
        (2,) [N.m] the torque limits (default: the model's ``tau_max1``, ``tau_max2``).
    fixed : tuple of str
        Parameters taken as known.
    patterns : TeachingPatterns, optional
        The logs' filtered patterns (for the model torque along them, the saturation test,
        and the velocity reversals named in the reasons a parameter is held).
    metadata : dict, optional
        JSON-ready, kept in the artifact.

    Returns
    -------
    Fit
        The identification and its trust.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return _identify(model, logs, start=start, tau_max=tau_max, fixed=fixed, patterns=patterns,
                         metadata=metadata)


@lru_cache(maxsize=8)
def _demand_function(smoothing: float, modelica: str | None) -> ca.Function:
    """``(q, qd, u (2,) each, p) -> torque (2,)``: the motor torque the model's servo
    demands under the command ``u`` (the torque at the acceleration the forward dynamics
    give; for the servo law ``Kt Kv (Kp (u - q) - qd)``: the gains alone, not the masses)."""
    model = NominalModel(sign_smoothing=smoothing, modelica=modelica)
    q, qd, u, p = ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("u", 2), ca.SX.sym("p", len(model.names))
    qdd = _forward(model, q, qd, u, p)[2:]
    return ca.Function("demanded_torque", [q, qd, u, p], [model.symbolic(q, qd, qdd, p)[1]])


def demanded_torque(model: NominalModel, q, qd, u) -> np.ndarray:
    """The motor torque (N, 2) [N.m] the model's servo demands under the logged commands
    ``u`` at the angles ``q`` and velocities ``qd`` (each (N, 2)): what saturates in the
    plant. It needs no acceleration, and for the servo law it depends on the gains only
    (nameplate values), not on the masses and friction an identification moves."""
    from pycontrol.kernels import evaluate_rows

    f = _demand_function(model.sign_smoothing, model.modelica)
    return evaluate_rows(f, [q, qd, u], model.p)[0]


def _torque_ratio(model: NominalModel, segments: _Segments, logs: list[AngleLog], patterns, tau_max,
                  length: int) -> tuple[np.ndarray, str, bool]:
    """Per segment and sample the largest ``|torque| / tau_max`` of either joint (S, L + 1),
    what it was read from, and whether that is the log itself (True) or the servo's demand
    under the model (False: interpolated from the patterns' times, the larger of each
    sample's and its neighbours')."""
    limit = np.asarray(tau_max, float)
    ratio = np.zeros((len(segments), length + 1))
    if all(log.tau is not None and np.isfinite(log.tau).all() for log in logs):
        for s in range(len(segments)):
            tau = logs[segments.log[s]].tau[segments.start[s]:segments.start[s] + length + 1]
            ratio[s] = np.max(np.abs(tau) / limit, axis=1)
        return ratio, "the logged torques", True
    if patterns is None:
        return ratio, "not checked: no torque columns and no patterns", True
    torque = np.max(np.abs(demanded_torque(model, patterns.q, patterns.qd, patterns.u)) / limit, axis=1)
    which = np.cumsum(np.concatenate([[False], np.diff(patterns.t) < 0]))  # the logs' times restart
    offsets = np.arange(length + 1) * logs[0].h
    for i in range(len(logs)):
        rows = which == i
        here = np.flatnonzero(segments.log == i)
        if not rows.any() or not len(here):
            continue
        times = segments.t0[here][:, None] + offsets[None, :]
        at = np.interp(times.ravel(), patterns.t[rows], torque[rows]).reshape(times.shape)
        ratio[here] = np.maximum(at, np.maximum(np.roll(at, 1, axis=1), np.roll(at, -1, axis=1)))
    return ratio, "the torque the servo demands under the logged commands (the model's gains)", False


@dataclass
class _Prepared:
    """The logs cut into shooting segments, each used up to its first saturated sample."""

    h: float                 # [s] the logs' step
    length: int              # holds per segment
    segments: _Segments      # every segment, ``used`` set
    saturated: np.ndarray    # (S,) segments with fewer than MIN_SAMPLES used samples
    saturation_source: str   # what the saturation test read
    tail: int                # samples after the last whole segment of each log
    noise: np.ndarray        # (2,) [rad] the noise level of the angles, per joint
    weights: np.ndarray      # (2,) [1/rad] the residual's weights, 1 / noise

    @property
    def kept(self) -> _Segments:
        return self.segments.select(~self.saturated)


def _prepare(model: NominalModel, logs: list[AngleLog], tau_max, patterns) -> _Prepared:
    """The segments of ``logs`` (one step for all), the saturation test under ``model``'s
    gains (the logged torques when there are any), and the noise level."""
    if not logs:
        raise IdentificationError("output error: no log given")
    h = logs[0].h
    for log in logs[1:]:
        if abs(log.h - h) > 1e-9 * h:
            raise IdentificationError(f"output error: the logs have different steps ({logs[0].name}: {h:g} s, "
                                      f"{log.name}: {log.h:g} s); resample them to one")
    length = max(int(round(SEGMENT / h)), 4)
    if tau_max is None:
        tau_max = (model.parameters.get("tau_max1", math.inf), model.parameters.get("tau_max2", math.inf))
    segments = _segments(logs, length)
    tail = sum(len(log.t) - 1 - ((len(log.t) - 1) // length) * length for log in logs)
    # the demand under the nominal gains (nameplate values): the data determine only the
    # gains' products with the masses, and an estimate that moved them must not move the test
    ratio, saturation_source, logged = _torque_ratio(model, segments, logs, patterns, tau_max, length)
    # a segment is used up to its first sample at a torque limit (the simulation from its
    # start holds until then), if that leaves at least MIN_SAMPLES
    used = np.cumsum(ratio >= (1 - 1e-6 if logged else 1 - SATURATION_MARGIN), axis=1) == 0
    saturated = used.sum(axis=1) < MIN_SAMPLES
    if saturated.all():
        raise IdentificationError("output error: every segment of the logs reaches a torque limit")
    noise = np.array([np.median([noise_level(log.q)[j] for log in logs]) for j in range(2)])
    return _Prepared(h, length, replace(segments, used=used.astype(float)), saturated, saturation_source, int(tail),
                     noise, 1.0 / np.maximum(noise, NOISE_FLOOR))


def angle_errors(reference: NominalModel, models: list[NominalModel], samples: list, *, tau_max,
                 steps: int | None = None) -> list[float]:
    """How well each model predicts the angles of ``samples``: the RMS of the angle residual
    over the samples below the torque limits, in units of the logs' noise level (1: the
    model explains the logs to their noise), each model simulated under the logged
    commands from every segment's initial state fitted to the angles, its parameters fixed.

    Parameters
    ----------
    reference : NominalModel
        Its gains give the saturation test: every model is judged on the same samples.
    models : list of NominalModel
        The models to judge.
    samples : list of LogSamples
        The logs (a held-out part).
    tau_max : array_like
        (2,) [N.m] the torque limits.
    steps : int, optional
        Runge-Kutta steps per hold (default: what ``reference`` needs along the logs).

    Returns
    -------
    list of float
        One error [1] per model (inf for a model whose simulation diverges from the log).
    """
    from threadpoolctl import threadpool_limits

    patterns, _ = log_patterns(reference, samples, tau_max)
    logs = [AngleLog.from_samples(s) for s in samples]
    with threadpool_limits(limits=1, user_api="blas"):
        prepared = _prepare(reference, logs, tau_max, patterns)
        kept = prepared.kept
        steps = steps or substeps(reference, kept.q.reshape(-1, 2), prepared.h)
        x_start = _initial_states(kept, prepared.h)
        out = []
        for model in models:
            problem = _Problem(model, kept, prepared.h, prepared.weights, steps)
            try:
                x0 = _fit_states(problem, model.p, x_start.copy())
                error = float(np.sqrt(np.sum(problem.residual(model.p, x0) ** 2) / (2 * kept.used.sum())))
            except (_Diverged, np.linalg.LinAlgError):
                error = math.inf  # its simulation does not follow the log at all
            out.append(error if math.isfinite(error) else math.inf)
    return out


def _identify(model, logs, *, start, tau_max, fixed, patterns, metadata) -> Fit:
    prepared = _prepare(model, logs, tau_max, patterns)
    h, length, segments, saturated = prepared.h, prepared.length, prepared.segments, prepared.saturated
    saturation_source, tail, noise, weights = (prepared.saturation_source, prepared.tail, prepared.noise,
                                               prepared.weights)
    start_model = start.model if start is not None else model
    free = [n for n in model.names if n not in fixed]
    coords = _Coordinates(model, free, linear=True)
    theta = np.zeros(len(free))
    if start is not None:
        theta = np.array([_theta_of(coords, n, start.parameters[n]) for n in free])
    kept = segments.select(~saturated)
    x0 = _initial_states(kept, h)
    steps = substeps(start_model, kept.q.reshape(-1, 2), h)
    # a long log: the fit first on FIRST_SEGMENTS of its segments spread evenly over it, then
    # on all of them from there (a few iterations), their states fitted first
    chosen = np.zeros(len(kept), bool)
    chosen[np.unique(np.linspace(0, len(kept) - 1, min(len(kept), FIRST_SEGMENTS)).round().astype(int))] = True
    theta, x0[chosen], steps, fitted = _passes(model, kept.select(chosen), h, weights, coords, theta, x0[chosen],
                                               steps)
    if not chosen.all():
        x0[~chosen] = _fit_states(_Problem(model, kept.select(~chosen), h, weights, steps), coords.p(theta),
                                  x0[~chosen])
        theta, x0, steps, fitted = _passes(model, kept, h, weights, coords, theta, x0, steps, states=False)
    r = fitted.r
    # the base set (as in identify): one parameter per direction the data see; the others
    # (the model's exact symmetries: the torque scale against the gains, ...) are held where
    # the fit left them (at its minimum: holding them at their start values instead moved
    # plant A's cost from 43636 to 1.9e7). The base set's information matrix is the fit's,
    # restricted to it: its standard errors.
    from scipy.linalg import qr

    s, vt = _eig_desc(fitted.information)
    rank = int(np.count_nonzero(s > s[0] * NULL_DIRECTION))
    _, _, pivots = qr(vt[:rank], pivoting=True)
    index = sorted(pivots[:rank].tolist())
    base_names = [free[k] for k in index]
    values = dict(model.parameters)
    values.update(zip(free, coords.p(theta)[coords.index].tolist()))
    sub = _Coordinates(NominalModel(values, sign_smoothing=model.sign_smoothing, modelica=model.modelica), base_names,
                       linear=True)
    p = sub.p(np.array([_theta_of(sub, n, values[n]) for n in base_names]))
    scale = sub.dp_dtheta(p) / coords.dp_dtheta(p)[index]   # d theta / d theta_base
    hred_b = fitted.information[np.ix_(index, index)] * np.outer(scale, scale)
    count = 2 * int(kept.used.sum())   # the residuals the fit used
    sigma = math.sqrt(fitted.cost / max(count - 4 * len(kept) - len(base_names), 1))
    s_b, _ = _eig_desc(hred_b)
    cov = np.linalg.pinv(hred_b) * sigma ** 2
    errors = {n: float(math.sqrt(max(cov[k, k], 0.0)) * sub.dp_dtheta(p)[k]) for k, n in enumerate(base_names)}
    determined = _determined_coefficients(model, values, free, vt[:rank], sub, base_names, cov, direction_coords=coords)
    held_names = [n for n in free if n not in base_names]
    held = _held_reasons(model, patterns, held_names, vt[:rank], free, base_names) if patterns is not None else \
        {n: "the data do not determine it" for n in held_names}
    uncertain = [n for n in base_names if errors[n] > UNCERTAIN * abs(values[n])]
    low, high = coords.theta_bounds()
    bounded = [f"{free[k]} = {values[free[k]]:.3g}" for k in index if not low[k] + 1e-9 < theta[k] < high[k] - 1e-9]
    residual = r.reshape(len(kept), length + 1, 2) / weights
    rms = np.sqrt(np.sum(residual ** 2, axis=(0, 1)) / kept.used.sum())
    worst = []
    for j in range(2):
        s_idx, k = np.unravel_index(int(np.argmax(np.abs(residual[:, :, j]))), residual.shape[:2])
        worst.append((logs[kept.log[s_idx]].name, float(kept.t0[s_idx] + k * h)))
    left_out = {"saturated": int(segments.used.size - kept.used.sum()), "saturation_source": saturation_source,
                "tail": int(tail)}
    trust = trust_lines(noise, rms, worst, left_out, uncertain, bounded)
    samples = sum(len(log.t) for log in logs)
    digest = hashlib.sha256()
    for log in logs:
        for a in (log.t, log.u, log.q):
            digest.update(np.ascontiguousarray(a).tobytes())
    data = {"sha256": digest.hexdigest(), "patterns": int(samples), "samples": int(samples),
            "logs": [log.name for log in logs], "source": ", ".join(log.name for log in logs)}
    if patterns is not None:
        data["patterns_sha256"] = data_digest(patterns)
    identified = IdentifiedModel(
        parameters=values, start=dict(model.parameters), sign_smoothing=model.sign_smoothing, base=base_names,
        standard_errors=errors, held=held, determined=determined, scales=dict(coords.additive),
        condition=float(s_b[0] / max(s_b[-1], s_b[0] * 1e-16)) if len(s_b) else 1.0,
        residual_rms={"angles_after": rms.tolist(), "noise": noise.tolist()},
        data=data, method="output_error", trust=tuple(trust),
        metadata={**(metadata or {}), "segment_s": SEGMENT, "substeps": steps, "segments": int(len(kept)),
                  "left_out": left_out, "start": "equation error" if start is not None else "nominal"})
    return Fit(model=identified, noise=noise, residual_rms=rms, worst_time=worst, left_out=left_out)


def _theta_of(coords: _Coordinates, name: str, value: float) -> float:
    i = coords.names.index(name)
    if name in coords.additive:
        return value / coords.additive[name]
    return math.log(max(value, 1e-300) / coords.start[i])


def unsaturated(model: NominalModel, patterns, tau_max):
    """``patterns`` with the samples where the servo's demanded torque (under ``model``'s
    gains, [demanded_torque][pycontrol.learning.output_error.demanded_torque]) reaches
    ``(1 - SATURATION_MARGIN) tau_max`` marked invalid for both joints, and their count."""
    limit = np.asarray(tau_max, float)
    hot = np.any(np.abs(demanded_torque(model, patterns.q, patterns.qd, patterns.u)) >= (1 - SATURATION_MARGIN) * limit,
                 axis=1)
    valid = patterns.valid & ~hot[:, None]
    return replace(patterns, valid=valid), int(hot.sum())


def identify_logs(model: NominalModel, samples: list, *, tau_max=None, method: str = "output_error",
                  metadata: dict | None = None, log=None) -> IdentifiedModel:
    """Identify ``model``'s parameters from several logs of one arm: equation error on the
    filtered patterns (the start), then, by default, output error on the angles.

    Parameters
    ----------
    model : NominalModel
        The nominal model (the start).
    samples : list of LogSamples
        The logs ([read_samples][pycontrol.learning.logs.read_samples]), one step for all.
    tau_max : array_like, optional
        (2,) [N.m] the torque limits; default the model's ``tau_max1``, ``tau_max2``.
    method : str
        ``"output_error"`` (default) or ``"equation_error"`` (the start alone).
    metadata : dict, optional
        JSON-ready, kept in the artifact.
    log : callable, optional
        Takes the lines said on the console (what was left out, the trust lines).

    Returns
    -------
    IdentifiedModel
        The identification (its ``trust`` lines say what to trust it for).
    """
    from pycontrol.learning.identify import identify

    if method not in ("output_error", "equation_error"):
        raise IdentificationError(f"identification = {method!r}: 'output_error' or 'equation_error'")
    if not samples:
        raise IdentificationError("no log given")
    if tau_max is None:
        tau_max = (model.parameters.get("tau_max1", math.inf), model.parameters.get("tau_max2", math.inf))
    patterns, hot = log_patterns(model, samples, tau_max)
    meta = {**(metadata or {}), "logs": [str(s.path) for s in samples]}
    thin = 1 if method == "equation_error" else max(1, math.ceil(len(patterns) / START_PATTERNS))
    start = identify(model, patterns.every(thin), metadata=meta)
    if method == "equation_error":
        trust = (f"left out {hot} patterns where the servo's demanded torque reaches its limit",) if hot else ()
        return replace(start, trust=start.trust + trust)
    fit = identify_output_error(model, [AngleLog.from_samples(s) for s in samples], start=start, tau_max=tau_max,
                                patterns=patterns, metadata=meta)
    if log:
        for line in fit.model.trust:
            log(f"identification: {line}")
    return fit.model


def log_patterns(model: NominalModel, samples: list, tau_max):
    """The teaching patterns of several logs, drive after drive, the saturated ones marked.

    Parameters
    ----------
    model : NominalModel
        Its gains give the servo's demanded torque for a log without torque columns
        ([unsaturated][pycontrol.learning.output_error.unsaturated]).
    samples : list of LogSamples
        The logs.
    tau_max : array_like
        (2,) [N.m] the torque limits.

    Returns
    -------
    tuple
        (TeachingPatterns, the count of patterns left out as saturated by the demand).
    """
    from pycontrol.learning.logs import patterns_from_samples

    patterns = None
    for s in samples:
        logged = all(x is not None for x in s.tau)
        part = patterns_from_samples(s, tau_max=tau_max if logged else None)
        patterns = part if patterns is None else patterns.concatenate(part)
    hot = 0
    if not all(all(x is not None for x in s.tau) for s in samples):
        patterns, hot = unsaturated(model, patterns, tau_max)
    return patterns, hot


def log_identification(model: NominalModel, samples: list, *, tau_max, method: str = "output_error", log=None):
    """The identification of logs for the held-out decisions of
    [fit_grounded][pycontrol.learning.grounded.fit_grounded], and how the held-out log
    judges a model.

    Parameters
    ----------
    model : NominalModel
        The start.
    samples : list of LogSamples
        The logs.
    tau_max : array_like
        (2,) [N.m] the torque limits.
    method : str
        ``"output_error"`` or ``"equation_error"``.
    log : callable, optional
        Takes the trust lines of the identification on every log.

    Returns
    -------
    tuple
        (``identify_part``, ``judge``): ``identify_part(part, metadata=None) ->
        IdentifiedModel``, ``"training"`` leaving out the last log (with one log, its last
        quarter), as ``split_holdout`` does with their patterns, ``"all"`` using every log;
        ``judge`` a [Judge][pycontrol.learning.grounded.Judge] of the held-out log by
        [angle_errors][pycontrol.learning.output_error.angle_errors] (output error; None
        for equation error: the command error judges).
    """
    from pycontrol.learning.grounded import Judge

    if len(samples) > 1:
        training, held = samples[:-1], samples[-1:]
    else:
        cut = int(0.75 * len(samples[0].t))
        training, held = [samples[0].part(0, cut)], [samples[0].part(cut, len(samples[0].t))]
    steps: dict = {}

    def identify_part(part: str, metadata: dict | None = None) -> IdentifiedModel:
        result = identify_logs(model, training if part == "training" else samples, tau_max=tau_max, method=method,
                               metadata=metadata, log=log if part == "all" else None)
        steps[part] = result.metadata.get("substeps")
        return result

    def errors(models: list) -> list[float]:
        return angle_errors(model, models, held, tau_max=tau_max, steps=steps.get("training"))
    judge = Judge(errors, "angle error on the held-out log (output error, in units of its noise level)") \
        if method == "output_error" else None
    return identify_part, judge
