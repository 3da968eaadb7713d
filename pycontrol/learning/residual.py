"""The gated residual network: what the nominal model gets wrong, learned where there is data.

The project's default learned controller (scenario key ``gnn``) commands the nominal
inverse dynamics plus a learned correction, ``u = u_nominal(q_d, qd_d, qdd_d) + c``. Per
joint j the correction has two parts, both linear in their weights, times a gate::

    c_j = g * ( sum_i v[i] R_ji / r_i  +  sum_t sum_k w[t, k] exp(-(x_t - m_k)^2 / (2 s^2)) )
    x_t = clip((z_t - centre_t) / half_range_t, -1, 1)
    g   = prod_d exp(-(max(d - margin, 0) / fade)^2 / 2)

* ``R_ji = d u_nominal,j / d p_i``: how the nominal inverse dynamics (eq. 12) change with
  each of the model's 20 parameters (masses, lengths, inertias, gains, friction), from the
  one CasADi definition (:attr:`pycontrol.model.dynamics.NominalModel.symbolic`), scaled
  by their RMS ``r_i`` over the patterns. A plant whose parameters differ from the model's
  has, to first order, a residual in their span: that part carries over to any motion
  (it is the nominal model's own structure: coupling through cos q2, the servo gains).
* One-input Gaussian units of the appendix's kind on ``units`` points ``m_k`` evenly
  spaced over each input's training range (``z = [q, qd, qdd, i, f]``, the paper's
  network inputs of eq. 16, ``s`` the spacing): what the model lacks in form, such as a
  Stribeck excess near zero speed (a function of ``qd``, resolved through the friction
  input ``f``, which spreads the velocity reversal over its Coulomb jump).
* The gate, one for both joints: the product runs over the distances ``d`` of the arm's
  whole state from where the patterns went
  ([`Envelope.gate_distances`][pycontrol.learning.envelope.Envelope.gate_distances], in
  half-ranges): the pair of the joints' angles in the joint-angle plane, and each joint's
  speed, acceleration, interference and friction inputs. So either joint's correction
  fades where any of them leaves the data (joint 2's torque depends on joint 1's angle
  through the coupling, and a torque the model lacks may depend on both). Inside, the
  gate is 1; up to ``margin`` outside (:data:`DEFAULT_MARGIN`) the correction holds
  (the units at their edge value, the regressors linear); further out it falls to zero
  over ``fade`` (:data:`DEFAULT_FADE`) and the command is the nominal inverse's: the
  learned controller is never worse than the model it started from there.

The weights are linear: :func:`fit_residual` solves ridge-regularized least squares on the
teaching patterns' residuals ``u_applied - u_nominal(actual motion)`` (a Cholesky solve,
deterministic). The formula is defined once, in CasADi (:func:`correction_function`): the
evaluation along a motion, the fit's design matrix and a controller FMU's C code all come
from it (compiled: :mod:`pycontrol.kernels`).

Why both parts, and why the margin (``bench/learning.py`` compares the variants): on
``scenarios/mismatch.toml`` (the paper's training curve only) the units alone learn what
the nominal model lacks; on the shipped square of plant B, where the nominal model is
wrong only in the centre of gravity of link 2 and the motor inertias, the units alone
learn nothing that carries over to the test motion, while the regressors do. The margin
:data:`DEFAULT_MARGIN` was once chosen on the shipped test motions; ``gnn`` no longer uses
it: its fit ([`fit_grounded`][pycontrol.learning.grounded.fit_grounded]) chooses the margin
by the held-out training motion (``pycontrol.learning.grounded.MARGINS``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from functools import lru_cache

import casadi as ca
import numpy as np

from pycontrol.errors import ContourError
from pycontrol.learning.artifact import Artifact
from pycontrol.learning.envelope import Envelope, EnvelopeError
from pycontrol.learning.network import FEATURES, features
from pycontrol.model.dynamics import PARAMETER_NAMES, NominalModel, check_parameters

#: Units per input and joint (grid points over the training range). First chosen on the
#: mismatch set's own test motions; checked since on plants and motions that are not
#: those (``scenarios/unmodeled/``: ripple_inside, ripple_mismatch_inside, tilt_inside,
#: ``--set training.units=N``): with 20 units the held-out motion dropped plant A's ripple
#: correction, with 40 and 80 it kept every one (80 a few times closer on the ripple, the
#: same on the tilt; its fit and command cost twice the columns).
DEFAULT_UNITS = 40
#: How far outside the covered values the correction holds, in half-ranges of the input.
DEFAULT_MARGIN = 0.5
#: Fade distance of the gate beyond the margin, in half-ranges (0.1: the correction is down
#: to exp(-1/2) at margin + 0.1 and to 1e-4 at margin + 0.43).
DEFAULT_FADE = 0.1
#: Ridge weight, relative: ``ridge * (number of patterns)`` is added to the normal matrix
#: of the (unit-scaled) columns.
DEFAULT_RIDGE = 1e-10
#: Parameters of the nominal model's vector ``p`` (its first block of ``theta``).
N_PARAMETERS = len(PARAMETER_NAMES)
#: The regressors per joint: the parameters of the paper's eq. 12. The Stribeck terms the
#: derived model also has (mu_s1, mu_s2, v_st) are not among them: at their nominal value
#: (mu_s = 0) d u / d v_st vanishes, and what a Stribeck plant adds is the units' to learn.
REGRESSORS = tuple(n for n in PARAMETER_NAMES if n not in ("mu_s1", "mu_s2", "v_st"))
N_REGRESSORS = len(REGRESSORS)
#: /3: one gate for both joints, over the joint-angle plane and the other inputs.
FILE_FORMAT = "pycontrol.residual/3"


class ResidualError(ContourError):
    """A residual network is malformed, cannot be fitted, or a file is not one."""


def joint_theta_size(units: int, cells: int) -> int:
    """Length of one joint's block in :func:`correction_function`'s parameters."""
    n = len(FEATURES)
    return n * units + 2 * N_REGRESSORS + 2 * n + n * cells


def theta_size(units: int, cells: int, plane_cells: int) -> int:
    """Length of :func:`correction_function`'s parameters: the model's, both joints'
    blocks, then the joint-angle plane's cells, ``margin`` and ``fade``."""
    return N_PARAMETERS + 2 * joint_theta_size(units, cells) + plane_cells ** 2 + 2


def basis_size(units: int) -> int:
    """Columns of one joint's design matrix: the regressors, then the units."""
    return N_REGRESSORS + len(FEATURES) * units


@lru_cache(maxsize=None)
def _nominal_terms(sign_smoothing: float) -> ca.Function:
    """``(q, qd, qdd, p) -> (u, i, f, du/dp (2, 20))`` of the nominal model (eq. 12), the
    derivatives in the :data:`REGRESSORS`."""
    q, qd, qdd, p = ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("qdd", 2), ca.SX.sym("p", N_PARAMETERS)
    u, _, interference, friction = NominalModel(sign_smoothing=sign_smoothing).symbolic(q, qd, qdd, p)
    regressors = ca.vertcat(*[p[PARAMETER_NAMES.index(n)] for n in REGRESSORS])
    return ca.Function("nominal_terms", [q, qd, qdd, p], [u, interference, friction, ca.jacobian(u, regressors)])


def _tag(value: float) -> str:
    return repr(float(value)).replace(".", "p").replace("-", "m").replace("+", "")


@lru_cache(maxsize=None)
def correction_function(units: int, cells: int, plane_cells: int, sign_smoothing: float) -> ca.Function:
    """Both joints' correction as a CasADi function, the formula of the module docstring:
    ``(q, qd, qdd (2,) each, theta) -> (u_nominal (2,), c (2,), gate (2,), basis (2 B,))``
    with ``B`` = :func:`basis_size` (joint 1's columns, then joint 2's: the gated regressors
    and units, what ``c`` weights; ``gate`` the one gate, twice). ``theta`` is the model's
    20 parameters, then per joint the weights ``v`` (20) and ``w`` (5 units, input by
    input), the regressor scales ``r`` (20), the envelope's ``centre`` (5), ``half_range``
    (5) and ``support`` (5 cells, 1 for a supported cell), then the joint-angle plane's
    cells (``plane_cells`` squared, row by row, 1 for a visited cell), ``margin`` and
    ``fade`` (:func:`theta_size`)."""
    inputs, (u_nom, corrections, gates, bases) = _correction_graph(units, cells, plane_cells, sign_smoothing)
    return ca.Function(f"gated_residual_{units}x{cells}x{plane_cells}_s{_tag(sign_smoothing)}", inputs,
                       [u_nom, ca.vertcat(*corrections), ca.vertcat(*gates), ca.vertcat(*bases)],
                       ["q", "qd", "qdd", "theta"], ["u_nominal", "c", "gate", "basis"])


@lru_cache(maxsize=None)
def gated_regressor_function(units: int, cells: int, plane_cells: int, sign_smoothing: float) -> ca.Function:
    """The gated, scaled regressors alone, ``(q, qd, qdd, theta) -> (2 x 20,)``: the first
    20 columns of each joint's ``basis`` of :func:`correction_function`, from the same
    expressions (the same operations, so the same bits), without the units' Gaussians."""
    inputs, (_, _, _, bases) = _correction_graph(units, cells, plane_cells, sign_smoothing)
    return ca.Function(f"gated_regressors_{units}x{cells}x{plane_cells}_s{_tag(sign_smoothing)}", inputs,
                       [ca.vertcat(*[basis[:N_REGRESSORS] for basis in bases])], ["q", "qd", "qdd", "theta"],
                       ["regressors"])


def _correction_graph(units: int, cells: int, plane_cells: int, sign_smoothing: float):
    """The symbols ``[q, qd, qdd, theta]`` and the expressions ``(u_nominal, [c_j], [gate_j],
    [basis_j])`` of :func:`correction_function`."""
    n = len(FEATURES)
    angle = FEATURES.index("q")
    q, qd, qdd = ca.SX.sym("q", 2), ca.SX.sym("qd", 2), ca.SX.sym("qdd", 2)
    theta = ca.SX.sym("theta", theta_size(units, cells, plane_cells))
    u_nom, interference, friction, regressors = _nominal_terms(sign_smoothing)(q, qd, qdd, theta[:N_PARAMETERS])
    tail = N_PARAMETERS + 2 * joint_theta_size(units, cells)
    plane = theta[tail:tail + plane_cells ** 2]
    margin, fade = theta[tail + plane_cells ** 2], theta[tail + plane_cells ** 2 + 1]
    grid = np.linspace(-1.0, 1.0, units)
    spacing = grid[1] - grid[0]

    def to_cells(x, count):
        """Distance of ``x`` to each of ``count`` equal cells of [-1, 1]."""
        width = 2.0 / count
        return [ca.fmax(-1.0 + width * c - x, 0) + ca.fmax(x - (-1.0 + width * (c + 1)), 0) for c in range(count)]

    def faded(d):
        return -0.5 * (ca.fmax(d - margin, 0) / fade) ** 2

    offset = N_PARAMETERS
    units_of, scale_of, weights_of, angles, log_gate = [], [], [], [], 0
    for j in range(2):
        parts = []
        for size in (N_REGRESSORS, n * units, N_REGRESSORS, n, n, n * cells):
            parts.append(theta[offset:offset + size])
            offset += size
        v, w, scale, centre, half, support = parts
        z = ca.vertcat(q[j], qd[j], qdd[j], interference[j], friction[j])
        x = (z - centre) / half
        phi = []
        for t in range(n):
            held = ca.fmin(ca.fmax(x[t], -1.0), 1.0)
            phi += [ca.exp(-0.5 * ((held - m) / spacing) ** 2) for m in grid]
            if t == angle:  # the angles count together, in the plane
                angles.append(to_cells(x[t], plane_cells))
                continue
            # distance to each cell, and a large one for the unsupported cells
            to_cell = [d + 1e3 * (1 - support[t * cells + c]) for c, d in enumerate(to_cells(x[t], cells))]
            log_gate = log_gate + faded(ca.mmin(ca.vertcat(*to_cell)))
        units_of.append(phi)
        scale_of.append(scale)
        weights_of.append(ca.vertcat(v, w))
    to_plane = [ca.fmax(angles[0][r], angles[1][c]) + 1e3 * (1 - plane[r * plane_cells + c])
                for r in range(plane_cells) for c in range(plane_cells)]
    gate = ca.exp(log_gate + faded(ca.mmin(ca.vertcat(*to_plane))))
    corrections, gates, bases = [], [], []
    for j in range(2):
        basis = gate * ca.vertcat(regressors[j, :].T / scale_of[j], *units_of[j])
        corrections.append(ca.dot(weights_of[j], basis))
        gates.append(gate)
        bases.append(basis)
    return [q, qd, qdd, theta], (u_nom, corrections, gates, bases)


@dataclass(frozen=True)
class GatedResidualNetwork(Artifact):
    """The learned correction of both joints (see the module docstring).

    Attributes
    ----------
    envelope : the teaching patterns' envelope (scaling, supported cells).
    regressor_weights : (2, 20) weights ``v`` of the scaled regressors [rad].
    regressor_scales : (2, 20) RMS of each regressor over the patterns (1 where zero).
    unit_weights : (2, 5, units) unit weights ``w`` [rad].
    margin, fade : how far outside the covered values the correction holds, and its fade
        distance beyond [half-ranges].
    nominal_parameters, sign_smoothing : the nominal model the features and ``u_nominal`` use.
    metadata : JSON-ready: what it was trained from.
    """

    FORMAT = FILE_FORMAT
    KIND = "gated residual network"

    envelope: Envelope
    regressor_weights: np.ndarray
    regressor_scales: np.ndarray
    unit_weights: np.ndarray
    nominal_parameters: dict[str, float]
    sign_smoothing: float = 0.0
    margin: float = DEFAULT_MARGIN
    fade: float = DEFAULT_FADE
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        if tuple(self.envelope.inputs) != FEATURES:
            raise ResidualError(f"the inputs must be {FEATURES}, got {self.envelope.inputs}")
        if self.envelope.plane is None:
            raise ResidualError("the envelope has no joint-angle plane (an envelope written before it was recorded)")
        arrays = {}
        for name, shape in (("regressor_weights", (2, N_REGRESSORS)), ("regressor_scales", (2, N_REGRESSORS))):
            a = np.array(getattr(self, name), float)
            if a.shape != shape or not np.all(np.isfinite(a)):
                raise ResidualError(f"{name} must be finite, shape {shape}, got {a.shape}")
            arrays[name] = a
        if np.any(arrays["regressor_scales"] <= 0):
            raise ResidualError("regressor_scales must be > 0")
        w = np.array(self.unit_weights, float)
        if w.ndim != 3 or w.shape[:2] != (2, len(FEATURES)) or w.shape[2] < 2 or not np.all(np.isfinite(w)):
            raise ResidualError(f"unit_weights must be finite, shape (2, {len(FEATURES)}, units >= 2), got {w.shape}")
        arrays["unit_weights"] = w
        for name, value in (("fade", self.fade), ("margin", self.margin)):
            if not (math.isfinite(value) and (value > 0 if name == "fade" else value >= 0)):
                raise ResidualError(f"{name} = {value!r}: must be a finite number {'> 0' if name == 'fade' else '>= 0'}")
        for name, a in arrays.items():
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "nominal_parameters",
                           check_parameters(self.nominal_parameters, where="nominal_parameters"))
        object.__setattr__(self, "metadata", json.loads(json.dumps(self.metadata)))

    @property
    def corrects(self) -> bool:
        """False when every weight is zero: the network commands its nominal model alone."""
        return bool(np.any(self.regressor_weights) or np.any(self.unit_weights))

    @property
    def units(self) -> int:
        return self.unit_weights.shape[2]

    @property
    def nominal(self) -> NominalModel:
        return NominalModel(self.nominal_parameters, sign_smoothing=self.sign_smoothing)

    def function(self) -> ca.Function:
        """:func:`correction_function` for this network's sizes."""
        return correction_function(self.units, self.envelope.cells, self.envelope.plane_cells, self.sign_smoothing)

    def theta(self) -> np.ndarray:
        """The parameter vector of :meth:`function`."""
        env = self.envelope
        blocks = [self.nominal.p]
        for j in range(2):
            blocks += [self.regressor_weights[j], self.unit_weights[j].ravel(), self.regressor_scales[j],
                       env.centre()[j], env.half_range()[j], env.support[j].ravel().astype(float)]
        blocks += [env.plane.ravel().astype(float), [self.margin, self.fade]]
        return np.concatenate(blocks)

    def features(self, q, qd, qdd) -> np.ndarray:
        """The paper's network inputs (N, 2, 5) along a motion (the envelope's inputs)."""
        return features(self.nominal, q, qd, qdd, friction=True)

    def coverage(self, motion):
        """The envelope's coverage of ``motion`` (with ``q, qd, qdd``)."""
        return self.envelope.coverage(self.features(motion.q, motion.qd, motion.qdd))

    def evaluate(self, q, qd, qdd) -> dict[str, np.ndarray]:
        """Along a desired motion (N, 2) arrays: ``u_nominal``, ``c`` and ``gate`` (N, 2) and
        ``basis`` (N, 2 B)."""
        from pycontrol.kernels import evaluate_rows

        out = evaluate_rows(self.function(), [q, qd, qdd], self.theta())
        return dict(zip(("u_nominal", "c", "gate", "basis"), out))

    def to_dict(self) -> dict:
        return {"format": FILE_FORMAT, "envelope": self.envelope.to_dict(),
                "regressor_weights": self.regressor_weights.tolist(),
                "regressor_scales": self.regressor_scales.tolist(), "unit_weights": self.unit_weights.tolist(),
                "margin": self.margin, "fade": self.fade,
                "nominal_parameters": dict(sorted(self.nominal_parameters.items())),
                "sign_smoothing": self.sign_smoothing, "metadata": self.metadata}

    @classmethod
    def from_dict(cls, data: dict, *, where: str = "residual network") -> "GatedResidualNetwork":
        if not isinstance(data, dict) or data.get("format") != FILE_FORMAT:
            raise ResidualError(f"{where}: format is {data.get('format') if isinstance(data, dict) else data!r}, "
                                f"expected {FILE_FORMAT!r}")
        try:
            return cls(envelope=Envelope.from_dict(data["envelope"], where=f"{where}: envelope"),
                       regressor_weights=np.asarray(data["regressor_weights"], float),
                       regressor_scales=np.asarray(data["regressor_scales"], float),
                       unit_weights=np.asarray(data["unit_weights"], float), margin=float(data["margin"]),
                       fade=float(data["fade"]), nominal_parameters=data["nominal_parameters"],
                       sign_smoothing=float(data["sign_smoothing"]), metadata=data.get("metadata", {}))
        except (ContourError, EnvelopeError) as exc:
            raise ResidualError(f"{where}: {exc}") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise ResidualError(f"{where}: malformed residual network: {exc!r}") from None

def fit_residual(model: NominalModel, patterns, *, units: int = DEFAULT_UNITS, margin: float = DEFAULT_MARGIN,
                 fade: float = DEFAULT_FADE, ridge: float = DEFAULT_RIDGE, cells: int | None = None,
                 metadata: dict | None = None):
    """Fit the correction to teaching patterns.

    Parameters
    ----------
    model : the nominal model (features, regressors and ``u_nominal``).
    patterns : :class:`pycontrol.learning.patterns.TeachingPatterns` of the actual plant (their
        ``u`` the applied command); saturated samples (``valid`` False) are left out.
    units, margin, fade, ridge : see the module docstring.
    cells : envelope cells per input (default :data:`pycontrol.learning.envelope.DEFAULT_CELLS`).

    Returns
    -------
    (network, record): the record has, per joint, the pattern count and the RMS of the
    residual target and of what is left of it on the patterns [rad].
    """
    from scipy.linalg import LinAlgError, cho_factor, cho_solve

    from pycontrol.learning.envelope import DEFAULT_CELLS

    if not (isinstance(units, int) and units >= 2):
        raise ResidualError(f"units = {units!r}: must be an integer >= 2")
    if not (math.isfinite(ridge) and ridge > 0):
        raise ResidualError(f"ridge = {ridge!r}: must be a finite number > 0")
    z = features(model, patterns.q, patterns.qd, patterns.qdd, friction=True)
    try:
        envelope = Envelope.of(z, FEATURES, t=patterns.t, valid=patterns.valid, cells=cells or DEFAULT_CELLS)
    except EnvelopeError as exc:
        raise ResidualError(f"teaching patterns: {exc}") from None
    zeros = np.zeros((2, N_REGRESSORS))
    network = GatedResidualNetwork(envelope=envelope, regressor_weights=zeros, regressor_scales=np.ones_like(zeros),
                                   unit_weights=np.zeros((2, len(FEATURES), units)),
                                   nominal_parameters=model.parameters, sign_smoothing=model.sign_smoothing,
                                   margin=margin, fade=fade, metadata=dict(metadata or {}))
    # the regressors' scales: their RMS, gated, over the patterns (the unit scales' network)
    from pycontrol.kernels import evaluate_rows

    (raw,) = evaluate_rows(gated_regressor_function(units, envelope.cells, envelope.plane_cells, model.sign_smoothing),
                           [patterns.q, patterns.qd, patterns.qdd], network.theta())
    size = basis_size(units)
    scales = np.ones((2, N_REGRESSORS))
    for j in range(2):
        rows = patterns.valid[:, j]
        rms = np.sqrt(np.mean(raw[rows, j * N_REGRESSORS:(j + 1) * N_REGRESSORS] ** 2, axis=0))
        scales[j] = np.where(rms > 0, rms, 1.0)
    network = replace(network, regressor_scales=scales)
    evaluated = network.evaluate(patterns.q, patterns.qd, patterns.qdd)
    target = patterns.u - evaluated["u_nominal"]
    v, w, record = np.zeros((2, N_REGRESSORS)), np.zeros((2, len(FEATURES), units)), {"joints": []}
    for j in range(2):
        rows = np.flatnonzero(patterns.valid[:, j])
        basis, y = evaluated["basis"][rows, j * size:(j + 1) * size], target[rows, j]
        normal = basis.T @ basis + ridge * len(rows) * np.eye(size)
        try:
            weights = cho_solve(cho_factor(normal), basis.T @ y)
        except LinAlgError as exc:
            raise ResidualError(f"joint {j + 1}: the residual fit's normal equations are singular: {exc}") from None
        if not np.all(np.isfinite(weights)):
            raise ResidualError(f"joint {j + 1}: the residual fit gave non-finite weights")
        v[j], w[j] = weights[:N_REGRESSORS], weights[N_REGRESSORS:].reshape(len(FEATURES), units)
        record["joints"].append({"patterns": int(len(rows)), "rms_target": float(np.sqrt(np.mean(y ** 2))),
                                 "rms_left": float(np.sqrt(np.mean((basis @ weights - y) ** 2)))})
    return replace(network, regressor_weights=v, unit_weights=w), record
