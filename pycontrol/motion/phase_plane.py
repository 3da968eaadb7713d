"""The path-following problem in the phase plane: limits, grid, constraints, time law.

Along a path ``q(s)`` (arc length ``s``) a time law is the squared path speed
``b(s) = sdot^2``; its derivative ``b' = 2 sddot``. On a grid ``s_0 < ... < s_N`` the
path acceleration ``a_i = (b_{i+1} - b_i) / (2 ds_i)`` is constant on each interval, so
the time law is exact and closed-form there (constant ``sddot``), ``dt_i = 2 ds_i /
(sqrt(b_i) + sqrt(b_{i+1}))``, and every limit is imposed at *both ends* of every interval
(with the one-sided path derivatives where the curvature jumps) and, for the torque, on
the quadratic through its ends and midpoint (a linear bound of the torque *inside* each
interval, see :meth:`PathProblem.rows`), not only at the nodes:

* motor torque (nominal model, friction included), ``|tau_j| <= tau_max_j``, with
  ``tau = A a + B b + V sqrt(b) + C`` (:func:`pycontrol.model.dynamics.path_torque_coefficients`);
* tool speed ``|v_ee| = sdot <= v_s`` (eq. 2), i.e. ``b <= v_s^2``;
* optionally the tool's acceleration ``|p' a + p'' b| <= a_max`` and, for a servo that
  holds each command over ``command_period``, the torque ripple that hold adds (below).

Constraints are linear in ``b`` except the viscous term ``V sqrt(b)`` and the ripple's
``sqrt(b)``; those are replaced by the tangent ``sqrt(b) <= (b + c^2) / (2 c)`` at a
linearization speed ``c`` per node (exact at ``b = c^2``; the solvers iterate ``c``), and
what the rows leave out (the steep viscous term at rest, the ripple of the torque's own
rate) is measured at the previous iterate and taken off the limits (:meth:`PathProblem.margin`).
Without viscous friction and command period a single LP is exact.

The paper's law lives here too (:func:`max_acceleration_profile`): its forward and
reverse maximum-acceleration passes are two-variable LPs per interval on the same rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pycontrol.model.dynamics import NominalModel, path_torque_coefficients
from pycontrol.errors import ContourError
from pycontrol.model.kinematics import ArmKinematics
from pycontrol.motion.paths import Path

#: smallest linearization speed [m/s] (b = 0 at rest has no tangent)
MIN_LINEARIZATION_SPEED = 1e-6
#: the margins a solver applies exceed the ones measured at its last iterate by this
#: fraction (plus MARGIN_FLOOR tau_max), so that one more iterate rarely needs more
MARGIN_SLACK = 0.25
MARGIN_FLOOR = 1e-6
#: a margin applied never takes more than this share of a torque limit, so the next
#: iterate (slower, and so with smaller margins) stays feasible: margins measured at a
#: fast iterate on a tight corner can exceed the limit itself (the hold ripple grows with
#: the torque's rate), and applied whole they would leave no timing at all
MARGIN_CAP = 0.9
#: sides of the polygon inscribed in the acceleration disk |a_ee| <= a_max on curved parts
ACCELERATION_POLYGON = 64


class LimitError(ContourError):
    """Limits are malformed or admit no motion along the path."""


@dataclass(frozen=True)
class Limits:
    """What the motion must honour.

    Parameters
    ----------
    tau_max : (2,) motor torque limits [N.m] (eq. 1; the plant FMU's defaults 2.0, 1.0).
    speed : assigned Cartesian speed v_s [m/s] (eq. 2).
    acceleration : optional bound on the tool's Cartesian acceleration [m/s^2].
    torque_rate : optional bound [N.m/s] on the torque's change from one grid interval's
        start to the next over the time between them (``optimal`` only; non-convex, Ipopt).
    command_period : optional hold period [s] of the servo's position commands. A command
        held over ``dt`` makes the servo torque ``Kt Kv (Kp (u - q) - qd)`` drift by
        ``Kt Kv (Kp qd + qdd) dt`` across each hold; with the feedforward averaged over the
        hold that is ``+-(dt/2) Kt Kv |Kp qd + qdd|`` around the planned torque. Given a
        period, that ripple is added to ``|tau|`` in the torque limit, so the plant's own
        torque stays within ``tau_max`` at every instant, not only on average.
    """

    tau_max: tuple[float, float] = (2.0, 1.0)
    speed: float = 0.2
    acceleration: float | None = None
    torque_rate: float | None = None
    command_period: float | None = None

    def __post_init__(self):
        tau = np.asarray(self.tau_max, dtype=float)
        if tau.shape != (2,) or not np.all(np.isfinite(tau)) or np.any(tau <= 0):
            raise LimitError(f"tau_max = {self.tau_max!r}: expected two finite torques > 0 [N.m]")
        object.__setattr__(self, "tau_max", (float(tau[0]), float(tau[1])))
        for name in ("speed", "acceleration", "torque_rate", "command_period"):
            value = getattr(self, name)
            if value is None and name != "speed":
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise LimitError(f"{name} = {value!r}: must be a finite number > 0")


def _left(s: np.ndarray) -> np.ndarray:
    """Arc lengths just below ``s``: the path's left limits at breakpoints."""
    return np.nextafter(s, -np.inf)


def path_grid(path: Path, *, ds: float = 5e-4, angle: float = 0.01) -> np.ndarray:
    """Grid of arc lengths [m] over ``path``: every breakpoint, spacing at most ``ds`` [m]
    and at most ``angle`` [rad] of tangent turn (dense on tight curves)."""
    if not (ds > 0 and angle > 0):
        raise LimitError(f"grid spacing ds = {ds!r} m and angle = {angle!r} rad must be > 0")
    pieces = []
    for a, b in zip(path.breakpoints[:-1], path.breakpoints[1:]):
        probe = path.evaluate(np.linspace(a, _left(np.array(b)), 65))
        curvature = float(np.max(np.hypot(*probe.ddp.T)))
        step = min(ds, angle / curvature) if curvature > 0 else ds
        pieces.append(np.linspace(a, b, max(3, math.ceil((b - a) / step) + 1)))
    return np.unique(np.concatenate(pieces))


def check_smooth(path: Path) -> None:
    """A limit-honouring time law needs a tangent that never jumps (no sharp corner)."""
    inner = path.breakpoints[1:-1]
    if inner.size == 0:
        return
    before, after = path.evaluate(_left(inner)), path.evaluate(inner)
    kinks = np.flatnonzero(np.hypot(*(before.dp - after.dp).T) > 1e-6)
    if kinks.size:
        x, y = after.p[kinks[0]]
        raise LimitError(f"the path has a sharp corner at s = {inner[kinks[0]]:.6g} m ({x:.6g}, {y:.6g}) m, "
                         "which no finite torque takes at speed; round it (polylines.RoundedPolyline)")


@dataclass(frozen=True)
class EndData:
    """Path and dynamics at one end of every interval, arrays (N, ...)."""

    s: np.ndarray
    dp: np.ndarray
    ddp: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    A: np.ndarray
    B: np.ndarray
    V: np.ndarray
    C_up: np.ndarray   # Coulomb term, worst case for the upper torque limit
    C_lo: np.ndarray   # ... for the lower one
    Minv: np.ndarray   # (N, 2, 2) inverse mass matrix


@dataclass(frozen=True)
class Rows:
    """Linear constraints ``lower <= alpha b_i + beta b_{i+1} <= upper`` per interval ``i``:
    arrays (N, R) for N intervals, R rows each."""

    alpha: np.ndarray
    beta: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


@dataclass
class PathProblem:
    """The discretized path-following problem: grid, dynamics at the ends and middle of
    every interval, limits, servo gains.

    Build with :meth:`build`; :meth:`rows` gives the linear constraints for given
    linearization speeds and margins, :meth:`torques` the exact torques of a profile.
    """

    path: Path
    s: np.ndarray
    left: EndData
    right: EndData
    middle: EndData
    limits: Limits
    model: NominalModel
    gains: dict

    @classmethod
    def build(cls, path: Path, limits: Limits, *, model: NominalModel | None = None,
              kinematics: ArmKinematics | None = None, ds: float = 5e-4,
              angle: float = 0.01) -> "PathProblem":
        """Discretize ``path`` (grid :func:`path_grid`) under ``limits``."""
        model = model or NominalModel()
        kinematics = kinematics or ArmKinematics.of(model)
        check_smooth(path)
        kinematics.check_reachable(path.extreme_points(), what="path point")
        s = path_grid(path, ds=ds, angle=angle)
        mu = np.array([model.parameters["mu1"], model.parameters["mu2"]])
        where = np.concatenate([s[:-1], _left(s[1:]), (s[:-1] + s[1:]) / 2])  # left, right, middle ends
        ps = path.evaluate(where)
        q, dq, ddq = kinematics.joint_derivatives(ps.p, ps.dp, ps.ddp)
        c = path_torque_coefficients(model, q, dq, ddq)
        minv = np.linalg.inv(c["M"])
        n = s.size - 1
        ends = [dict(s=where[k * n:(k + 1) * n], dp=ps.dp[k * n:(k + 1) * n], ddp=ps.ddp[k * n:(k + 1) * n],
                     dq=dq[k * n:(k + 1) * n], ddq=ddq[k * n:(k + 1) * n], A=c["A"][k * n:(k + 1) * n],
                     B=c["B"][k * n:(k + 1) * n], V=c["V"][k * n:(k + 1) * n], Minv=minv[k * n:(k + 1) * n])
                for k in range(3)]
        # Coulomb sign: sgn(qd) = sgn(q'); where q'_j changes sign within an interval (or is
        # zero at an end) either sign may act there, so both limits take the worse one
        sign_l, sign_r = np.sign(ends[0]["dq"]), np.sign(ends[1]["dq"])
        same = (sign_l == sign_r) & (sign_l != 0)
        for e in ends:
            sign = np.sign(e["dq"])
            e["C_up"] = np.where(same, mu * sign, mu)
            e["C_lo"] = np.where(same, mu * sign, -mu)
        p = model.parameters
        gains = {"K": np.array([p["Kp1"] * p["Kv1"] * p["Kt1"], p["Kp2"] * p["Kv2"] * p["Kt2"]]),
                 "KvKt": np.array([p["Kv1"] * p["Kt1"], p["Kv2"] * p["Kt2"]])}
        problem = cls(path=path, s=s, left=EndData(**ends[0]), right=EndData(**ends[1]),
                      middle=EndData(**ends[2]), limits=limits, model=model, gains=gains)
        problem._check_motion_possible(mu)
        return problem

    @property
    def ds(self) -> np.ndarray:
        """Interval lengths (N,) [m]."""
        return np.diff(self.s)

    @property
    def has_sqrt_terms(self) -> bool:
        """Whether some row depends on ``sqrt(b)`` (viscous friction, hold ripple)."""
        return self.limits.command_period is not None or bool(np.any(self.left.V != 0))

    @property
    def speed_cap(self) -> np.ndarray:
        """Upper bound of ``b`` at every node (N+1,) [m^2/s^2] from the speed limit."""
        return np.full(self.s.size, self.limits.speed ** 2)

    def _check_motion_possible(self, mu: np.ndarray) -> None:
        tau = np.array(self.limits.tau_max)
        for j in range(2):
            moving = np.abs(self.left.dq[:, j]) > 1e-9
            if np.any(moving) and mu[j] >= tau[j]:
                raise LimitError(f"tau_max{j + 1} = {tau[j]:g} N.m does not exceed the Coulomb (static) "
                                 f"friction mu{j + 1} = {mu[j]:g} N.m: joint {j + 1} cannot move, "
                                 "these limits admit no motion along the path")

    # --- linear constraints ---------------------------------------------------------------------------
    def rows(self, speed: np.ndarray, margin: tuple[np.ndarray, np.ndarray] | None = None) -> Rows:
        """Linear constraints for linearization speeds ``speed`` (N+1,) [m/s] per node.

        Torque rows at both ends of every interval, and for its inside two rows on the
        quadratic through the ends and the midpoint (value q_L, q_M, q_R): its maximum over
        the interval is at most ``max(q_L, q_R) + max(d, 0)``, ``d = q_M - (q_L + q_R) / 2``,
        so ``q_M + (q_L - q_R) / 2`` and ``q_M + (q_R - q_L) / 2`` within the limits (and the
        ends) bound the torque inside, and are linear in ``b``. ``margin`` (upper, lower),
        each (N, 2) [N.m], from :func:`next_margin`, tightens every torque limit.
        """
        c = np.maximum(speed, MIN_LINEARIZATION_SPEED)
        up_margin, lo_margin = (0.0, 0.0) if margin is None else margin
        tau = np.array(self.limits.tau_max)
        at_rest = np.zeros(c.size, bool)
        at_rest[[0, -1]] = True  # b = 0 is imposed at the ends, where sqrt(b) = 0 exactly
        mid_speed = np.sqrt((c[:-1] ** 2 + c[1:] ** 2) / 2)[:, None]
        ends = {"L": self._expressions(self.left, c[:-1, None], at_rest[:-1, None], (1.0, 0.0)),
                "R": self._expressions(self.right, c[1:, None], at_rest[1:, None], (0.0, 1.0)),
                "M": self._expressions(self.middle, mid_speed, np.zeros_like(mid_speed, bool), (0.5, 0.5))}
        c_up = {k: e.C_up for k, e in (("L", self.left), ("R", self.right), ("M", self.middle))}
        c_lo = {k: e.C_lo for k, e in (("L", self.left), ("R", self.right), ("M", self.middle))}
        c_up["LR"] = np.maximum(c_up["L"], c_up["R"])
        c_lo["LR"] = np.minimum(c_lo["L"], c_lo["R"])
        rows = []

        def add(expr, upper_c, lower_c):
            alpha, beta, gamma, side = expr
            none = np.full_like(gamma, np.inf)
            upper = tau - up_margin - upper_c - gamma if side in ("both", "up") else none
            lower = -tau + lo_margin - lower_c - gamma if side in ("both", "lo") else -none
            rows.append((alpha, beta, lower, upper))

        for k in ("L", "R"):
            for expr in ends[k]:
                add(expr, c_up[k], c_lo[k])
        for left, right, mid in zip(ends["L"], ends["R"], ends["M"]):
            for sign in (1.0, -1.0):
                combined = tuple(m + sign * (l - r) / 2 for l, r, m in zip(left[:3], right[:3], mid[:3]))
                add((*combined, mid[3]), c_up["LR"], c_lo["LR"])
        if self.limits.acceleration is not None:
            rows.extend(self._acceleration_rows())
        return Rows(*(np.concatenate([np.asarray(r[k], dtype=float) for r in rows], axis=1)
                      for k in range(4)))

    def _expressions(self, end: EndData, c_end: np.ndarray, rest: np.ndarray, weights) -> list:
        """Torque at one point of every interval (Coulomb term aside) as linear expressions
        ``alpha b_i + beta b_{i+1} + gamma`` (each (N, 2)) with the side they bound: the torque
        itself ("both"), or with a command period ``tau + E`` ("up") and ``tau - E`` ("lo")
        for every sign of the ripple's ``qdd`` terms. ``b`` at the point is
        ``weights[0] b_i + weights[1] b_{i+1}``; ``sqrt(b)`` by its tangent at ``c_end``."""
        ds = self.ds[:, None]
        w_left, w_right = weights
        # tau = A (b_{i+1} - b_i) / (2 ds) + B b_e + V (b_e + c^2) / (2 c)
        own = end.B + np.where(rest, 0.0, end.V / (2 * c_end))
        gamma = np.where(rest, 0.0, end.V * c_end / 2)
        alpha = -end.A / (2 * ds) + w_left * own
        beta = end.A / (2 * ds) + w_right * own
        if self.limits.command_period is None:
            return [(alpha, beta, gamma, "both")]
        # hold ripple E = (dt/2) G (K |q'| sdot + KvKt |q' a + q'' b|): sdot by its tangent, which
        # over-estimates it (conservative), and every sign of the two qdd terms
        half = self.limits.command_period / 2
        gain = half * self.ripple_gain(end)                                  # (N, j, i)
        k, kvkt = self.gains["K"], self.gains["KvKt"]
        speed_part = np.einsum("nji,i,ni->nj", gain, k, np.abs(end.dq))
        ripple_own = np.where(rest, 0.0, speed_part / (2 * c_end))          # sdot = 0 exactly at rest
        ripple_gamma = np.where(rest, 0.0, speed_part * c_end / 2)
        out = []
        for signs in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
            sig = np.array(signs, dtype=float)
            on_a = np.einsum("nji,i,ni->nj", gain, kvkt * sig, end.dq)
            on_b = np.einsum("nji,i,ni->nj", gain, kvkt * sig, end.ddq)
            e_alpha = -on_a / (2 * ds) + w_left * (on_b + ripple_own)       # E = e_alpha b_i + e_beta b_i+1
            e_beta = on_a / (2 * ds) + w_right * (on_b + ripple_own)        #     + ripple_gamma
            out.append((alpha + e_alpha, beta + e_beta, gamma + ripple_gamma, "up"))
            out.append((alpha - e_alpha, beta - e_beta, gamma - ripple_gamma, "lo"))
        return out

    def ripple_gain(self, end: EndData) -> np.ndarray:
        """(N, 2, 2) gain ``G`` of the hold ripple: the torque's deviation at a hold's ends
        is ``E = (dt/2) G (K |qd| + KvKt |qdd| + |tau_dot|)``, per joint.

        Within a hold the servo torque drifts at ``-(K qd + KvKt qdd)`` while the velocity
        loop feeds the drift back through ``qdd``: ``Lambda = diag(KvKt) |M^-1|``. With the
        hold's mean torque on plan, its value at the hold's start is amplified by
        ``(I - (dt/6) Lambda)^-1`` (first-order exact for a first-order loop).
        """
        lam = self.gains["KvKt"][None, :, None] * np.abs(end.Minv)
        return np.linalg.inv(np.eye(2)[None] - self.limits.command_period / 6 * lam)

    def _acceleration_rows(self):
        """``|p' a + p'' b_e| <= a_max`` at both ends. With ``p'`` orthogonal to ``p''`` (arc
        length) that is the disk ``a^2 + (kappa b_e)^2 <= a_max^2``: ``|a| <= a_max`` exactly,
        and on curved ends an inscribed regular polygon (conservative by at most
        ``1 - cos(pi / ACCELERATION_POLYGON)``, 0.12 %)."""
        bound = self.limits.acceleration
        n = len(self.ds)
        ds = self.ds[:, None]
        rows = [(-1 / (2 * ds), 1 / (2 * ds), np.full((n, 1), -bound), np.full((n, 1), bound))]
        angles = (np.arange(ACCELERATION_POLYGON) + 0.5) * 2 * math.pi / ACCELERATION_POLYGON
        n_a, n_b = np.cos(angles)[None], np.sin(angles)[None]
        for end, at_left in ((self.left, True), (self.right, False)):
            kappa = np.hypot(*end.ddp.T)[:, None]
            if not np.any(kappa > 0):
                continue
            alpha = -n_a / (2 * ds) + (n_b * kappa if at_left else 0.0)
            beta = n_a / (2 * ds) + (0.0 if at_left else n_b * kappa)
            upper = np.where(kappa > 0, bound * math.cos(math.pi / ACCELERATION_POLYGON), np.inf)
            rows.append((alpha, beta, np.full_like(alpha, -np.inf), np.broadcast_to(upper, alpha.shape)))
        return rows

    # --- exact evaluation and margins -----------------------------------------------------------------
    def torques(self, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact torques (no linearization) at both ends of every interval for profile ``b``
        (N+1,): two (N, 2) arrays, using the sign of ``q'`` at each end."""
        mu = np.array([self.model.parameters["mu1"], self.model.parameters["mu2"]])
        return tuple(self._smooth_torque(end, bb, b) + mu * np.sign(end.dq)
                     for end, bb in ((self.left, b[:-1]), (self.right, b[1:])))

    def _smooth_torque(self, end: EndData, b_end: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Torque (N, 2) at an end but the Coulomb term: ``A a + B b + V sqrt(b)``."""
        a = np.diff(b) / (2 * self.ds)
        return end.A * a[:, None] + end.B * b_end[:, None] + end.V * np.sqrt(np.maximum(b_end, 0.0))[:, None]

    def margin(self, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(upper, lower), each (N, 2) [N.m]: what the rows of :meth:`rows` leave out, for a
        profile ``b`` near the solution, by which the solvers tighten the limits:

        * the steep start of the viscous ``V sqrt(b)`` at rest, which the quadratic misses:
          the largest rise of the concave sqrt of a linear b over its chord,
          ``(sqrt b1 - sqrt b0)^2 / (4 (sqrt b0 + sqrt b1))``, less its rise at the midpoint
          (which the quadratic rows see); V > 0 lifts the torque, V < 0 lowers it;
        * with a command period, the hold ripple of the torque's own rate (:meth:`rate_margin`).
        """
        root = np.sqrt(np.maximum(b, 0.0))
        pair = root[:-1] + root[1:]
        rise = np.where(pair > 0, (root[1:] - root[:-1]) ** 2 / (4 * np.where(pair > 0, pair, 1.0)), 0.0)
        seen = np.sqrt((b[:-1] + b[1:]) / 2) - pair / 2  # the part the quadratic's midpoint sees
        rise = np.maximum(rise - seen, 0.0)[:, None]
        v = np.stack([self.left.V, self.middle.V, self.right.V])
        upper = np.max(np.maximum(v, 0.0), axis=0) * rise
        lower = np.max(np.maximum(-v, 0.0), axis=0) * rise
        rate = self.rate_margin(b)
        return (upper, lower) if rate is None else (upper + rate, lower + rate)

    def rate_margin(self, b: np.ndarray) -> np.ndarray | None:
        """(N, 2) [N.m] hold-ripple share of the planned torque's own rate for profile ``b``:
        ``(dt/2) G |tau_dot|`` with ``tau_dot`` the mean rate over each interval (no jump
        inside one); ``None`` without a command period."""
        if self.limits.command_period is None:
            return None
        left, right = self.torques(b)
        root = np.sqrt(np.maximum(b, 0.0))
        pair = root[:-1] + root[1:]
        dt_interval = 2 * self.ds / np.where(pair > 0, pair, np.inf)
        rate = np.abs(right - left) / np.where(dt_interval > 0, dt_interval, np.inf)[:, None]
        gain = self.limits.command_period / 2 * np.maximum(self.ripple_gain(self.left),
                                                           self.ripple_gain(self.right))
        return np.einsum("nji,ni->nj", gain, rate)


def next_margin(problem: PathProblem, b: np.ndarray, used: tuple | None) -> tuple[tuple, bool]:
    """Margins for the next iterate of a solver at profile ``b``, and whether ``b`` already
    honours the exact limits, i.e. the margins measured at ``b`` are within ``used``.

    The margins applied are the measured ones inflated by :data:`MARGIN_SLACK` and
    :data:`MARGIN_FLOOR`, and never shrink from one iterate to the next (iterates cannot
    cycle between active sets)."""
    measured = problem.margin(b)
    floor = MARGIN_FLOOR * max(problem.limits.tau_max)
    if used is None and not any(np.any(m > 0) for m in measured):
        return None, True
    if used is not None and all(np.all(m <= u) for m, u in zip(measured, used)):
        return used, True
    wanted = tuple(m * (1 + MARGIN_SLACK) + floor for m in measured)
    if used is not None:
        wanted = tuple(np.maximum(w, u) for w, u in zip(wanted, used))
    cap = MARGIN_CAP * np.asarray(problem.limits.tau_max, dtype=float)
    return tuple(np.minimum(w, cap) for w in wanted), False


# --- the paper's law (section III.2) in the phase plane -----------------------------------------------

def _max_first(rows: Rows, i: int, x_cap: float, y_cap: float) -> float:
    """Largest ``x = b_i`` in ``[0, x_cap]`` with some ``y = b_{i+1}`` in ``[0, y_cap]``
    satisfying interval ``i``'s rows (a two-variable LP, by its vertices); -1 if none."""
    al, be, lo, up = rows.alpha[i], rows.beta[i], rows.lower[i], rows.upper[i]
    fin_up, fin_lo = np.isfinite(up), np.isfinite(lo)
    normals = np.concatenate([np.column_stack([al, be])[fin_up], -np.column_stack([al, be])[fin_lo],
                              [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]])
    bounds = np.concatenate([up[fin_up], -lo[fin_lo], [x_cap, 0.0, y_cap, 0.0]])
    scale = np.maximum(np.hypot(*normals.T), 1e-300)
    normals, bounds = normals / scale[:, None], bounds / scale
    i1, i2 = np.triu_indices(len(bounds), 1)
    det = normals[i1, 0] * normals[i2, 1] - normals[i1, 1] * normals[i2, 0]
    ok = np.abs(det) > 1e-14
    i1, i2, det = i1[ok], i2[ok], det[ok]
    x = (bounds[i1] * normals[i2, 1] - bounds[i2] * normals[i1, 1]) / det
    y = (normals[i1, 0] * bounds[i2] - normals[i2, 0] * bounds[i1]) / det
    slack = 1e-12 * (1 + np.abs(bounds[:, None]))
    feasible = np.all(normals @ np.vstack([x, y]) <= bounds[:, None] + slack, axis=0)
    return float(np.max(x[feasible])) if np.any(feasible) else -1.0


def _max_second(rows: Rows, i: int, x: float, y_cap: float) -> float:
    """Largest ``y = b_{i+1}`` in ``[0, y_cap]`` satisfying interval ``i``'s rows with
    ``b_i = x`` fixed; -1 if none."""
    al, be, lo, up = rows.alpha[i], rows.beta[i], rows.lower[i], rows.upper[i]
    rest_lo, rest_up = lo - al * x, up - al * x
    pos, neg, zero = be > 1e-300, be < -1e-300, np.abs(be) <= 1e-300
    if np.any(zero & ((rest_lo > 1e-12) | (rest_up < -1e-12))):
        return -1.0
    top = min([y_cap, *(rest_up[pos] / be[pos]), *(rest_lo[neg] / be[neg])])
    bottom = max([0.0, *(rest_lo[pos] / be[pos]), *(rest_up[neg] / be[neg])])
    return top if top >= bottom - 1e-12 * (1 + abs(top)) else -1.0


def max_acceleration_profile(problem: PathProblem, cap: np.ndarray, *, passes: int = 6) -> np.ndarray:
    """The fastest ``b`` under ``cap`` (N+1,) built by the paper's two strategies.

    Reverse pass from the end at rest ("reverse path", maximum deceleration) gives the
    largest speeds from which the rest of the path can still be followed; the forward pass
    from the start at rest accelerates as hard as the joint torques allow ("maximum joint
    acceleration strategy") and rides the cap where it reaches it (the assigned speed v_s
    between the switch points P1 and P2 of Fig. 4, the corner speed v_t on arcs). The
    ``sqrt(b)`` terms are re-linearized, and the margins of :meth:`PathProblem.margin`
    re-evaluated, at the previous pass's profile.
    """
    n = problem.s.size
    speed = np.sqrt(cap)
    b = None
    margin = None
    for _ in range(passes):
        rows = problem.rows(speed, margin)
        reach = np.empty(n)
        reach[-1] = 0.0
        for i in range(n - 2, -1, -1):
            reach[i] = _max_first(rows, i, cap[i] if i > 0 else 0.0, reach[i + 1])
            if reach[i] < 0:
                raise LimitError(f"no timing reaches the end of the path from s = {problem.s[i]:.6g} m "
                                 "under these limits")
        b = np.empty(n)
        b[0] = 0.0
        for i in range(n - 1):
            b[i + 1] = _max_second(rows, i, b[i], min(cap[i + 1], reach[i + 1]))
            if b[i + 1] < 0:
                raise LimitError(f"the forward pass stalls at s = {problem.s[i + 1]:.6g} m under these "
                                 "limits")
        b[-1] = 0.0
        new_speed = np.sqrt(b)
        moved = np.max(np.abs(new_speed - speed)) if problem.has_sqrt_terms else 0.0
        margin, honoured = next_margin(problem, b, margin)
        if honoured and moved < 1e-6:
            break
        speed = new_speed
    return b


def constant_speed_limit(problem: PathProblem, start: float, end: float) -> float:
    """Largest ``b`` [m^2/s^2] at which the stretch ``[start, end]`` of the path can be
    followed at constant speed (``a = 0``) within the torque limits (and v_s)."""
    inside = (problem.s[:-1] >= start - 1e-12) & (problem.s[1:] <= end + 1e-12)
    top = problem.limits.speed ** 2
    best, margin = top, None
    for _ in range(8):
        rows = problem.rows(np.full(problem.s.size, math.sqrt(best)), margin)
        gain = (rows.alpha + rows.beta)[inside]  # b_i = b_{i+1} = b
        up, lo = rows.upper[inside], rows.lower[inside]
        if np.any((gain == 0) & ((lo > 0) | (up < 0))):
            return 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            caps = np.concatenate([(up / gain)[gain > 0], (lo / gain)[gain < 0]])
        new = float(np.clip(caps.min(), 0.0, top)) if caps.size else top
        moved = abs(math.sqrt(new) - math.sqrt(best))
        margin, honoured = next_margin(problem, np.full(problem.s.size, new), margin)
        best = new
        if honoured and moved < 1e-6:
            break
    return best
