"""The gated residual network: what the nominal model gets wrong, learned where there is data.

The project's default learned controller (scenario key ``gnn``) commands the nominal
inverse dynamics plus a learned correction, ``u = u_nominal(q_d, qd_d, qdd_d) + c(z)``,
with ``z`` the paper's network inputs (``q, qd, qdd, i, f`` per joint, the nominal model's
interference and friction features, eq. 16). Per joint j the correction is a Gaussian
network of the appendix's kind, one-input units on a grid over each input's training
range, times a gate::

    c_j(z) = g_j(z) * sum_t sum_k w[t, k] exp(-(x_t - m_k)^2 / (2 s^2)),
    x_t = clip((z_t - centre_t) / half_range_t, -1, 1)
    g_j(z) = prod_t exp(-(max(d_t(z) - margin, 0) / fade)^2 / 2)

``m_k`` are ``units`` points evenly spaced over [-1, 1] (the training range), ``s`` their
spacing, ``d_t`` the distance of input t from the values the patterns covered
(:class:`pycontrol.learning.envelope.Envelope`, in half-ranges). Where the patterns were,
the gate is 1 and the network is a sum of one-input functions of the features; up to
``margin`` outside (:data:`DEFAULT_MARGIN`) each function holds its edge value (a test
motion a little beyond the training range, as the paper's test circle is beyond its
training curve in q, keeps the correction); further out the correction falls to zero
over ``fade`` (:data:`DEFAULT_FADE`) and the command is the nominal inverse's: the learned
controller is never worse than the model it started from there. Sums of one-input functions, unlike
units in the joint input space, carry what they learned on one motion to another that
visits the same input values (the paper's test circle from its training curve).

The weights are linear: :func:`fit_residual` solves ridge-regularized least squares on the
teaching patterns' residuals ``u_applied - u_nominal(actual motion)`` (a Cholesky solve,
deterministic). The formula is defined once, in CasADi (:func:`joint_function`): the
evaluation along a motion and the fit's design matrix come from the same function,
compiled (:mod:`pycontrol.kernels`), and it is what a controller FMU's C code is
generated from.

Measured on ``scenarios/mismatch.toml`` (nominal inverse 0.346 mm on the test circle,
training curve at the same centre, one round, the default sizes): 0.0028 mm (25 units,
120x), 0.00083 mm (40 units, 414x); the paper's GNN-FC reaches 0.033 mm there.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from pycontrol.errors import ContourError
from pycontrol.learning.envelope import Envelope, EnvelopeError
from pycontrol.learning.network import FEATURES, features
from pycontrol.model.dynamics import NominalModel, check_parameters

#: Units per input and joint (grid points over the training range).
DEFAULT_UNITS = 40
#: How far outside the covered values the correction holds, in half-ranges of the input.
DEFAULT_MARGIN = 0.25
#: Fade distance of the gate beyond the margin, in half-ranges (0.1: the correction is down
#: to exp(-1/2) at margin + 0.1 and to 1e-4 at margin + 0.43).
DEFAULT_FADE = 0.1
#: Ridge weight, relative: ``ridge * (number of patterns)`` is added to the normal matrix
#: of the unit outputs (each of order 1).
DEFAULT_RIDGE = 1e-10
#: Samples per call of the compiled evaluation kernel.
BLOCK = 512
FILE_FORMAT = "pycontrol.residual/1"


class ResidualError(ContourError):
    """A residual network is malformed, cannot be fitted, or a file is not one."""


@lru_cache(maxsize=None)
def joint_function(n: int, units: int, cells: int) -> ca.Function:
    """One joint's correction as a CasADi function, the formula of the module docstring:
    ``(z (n,), w (n*units,), centre (n,), half_range (n,), support (n*cells,), margin, fade)
    -> (c, gate, dc/dw (n*units,))``; ``support`` is 1 for a supported envelope cell, else 0."""
    z, w = ca.SX.sym("z", n), ca.SX.sym("w", n * units)
    centre, half, support = ca.SX.sym("centre", n), ca.SX.sym("half_range", n), ca.SX.sym("support", n * cells)
    margin, fade = ca.SX.sym("margin"), ca.SX.sym("fade")
    grid = np.linspace(-1.0, 1.0, units)
    spacing = grid[1] - grid[0]
    width = 2.0 / cells
    left = -1.0 + width * np.arange(cells)
    x = (z - centre) / half
    phi, log_gate = [], 0
    for t in range(n):
        held = ca.fmin(ca.fmax(x[t], -1.0), 1.0)
        phi += [ca.exp(-0.5 * ((held - m) / spacing) ** 2) for m in grid]
        # distance to each cell, and a large one for the unsupported cells
        to_cell = [ca.fmax(a - x[t], 0) + ca.fmax(x[t] - a - width, 0) + 1e3 * (1 - support[t * cells + c])
                   for c, a in enumerate(left)]
        d = ca.fmax(ca.mmin(ca.vertcat(*to_cell)) - margin, 0)
        log_gate = log_gate - 0.5 * (d / fade) ** 2
    gate = ca.exp(log_gate)
    basis = gate * ca.vertcat(*phi)
    return ca.Function("gated_residual", [z, w, centre, half, support, margin, fade],
                       [ca.dot(w, basis), gate, basis],
                       ["z", "w", "centre", "half_range", "support", "margin", "fade"], ["c", "gate", "basis"])


@lru_cache(maxsize=None)
def _kernel(n: int, units: int, cells: int) -> ca.Function:
    from pycontrol.kernels import compiled

    one = joint_function(n, units, cells)
    name = f"gated_residual_{n}x{units}x{cells}_b{BLOCK}"
    mapped = one.map(name, "serial", BLOCK, [1, 2, 3, 4, 5, 6], [])
    return compiled([mapped], stem=name)[name]


def _evaluate(n, units, cells, z, *args) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The kernel over the rows of ``z`` (N, n): (c (N,), gate (N,), basis (N, n*units))."""
    kernel = _kernel(n, units, cells)
    count = len(z)
    padded = np.zeros((n, -(-count // BLOCK) * BLOCK))
    padded[:, :count] = z.T
    out = [[], [], []]
    for start in range(0, padded.shape[1], BLOCK):
        for i, value in enumerate(kernel(padded[:, start:start + BLOCK], *args)):
            out[i].append(np.asarray(value))
    c, gate, basis = (np.concatenate(parts, axis=1) for parts in out)
    return c[0, :count], gate[0, :count], basis[:, :count].T


@dataclass(frozen=True)
class GatedResidualNetwork:
    """The learned correction of both joints (see the module docstring).

    Attributes
    ----------
    envelope : the teaching patterns' envelope (scaling, supported cells).
    weights : (2, n, units) unit weights [rad].
    margin, fade : how far outside the covered values the correction holds, and its fade
        distance beyond [half-ranges].
    nominal_parameters, sign_smoothing : the nominal model the features and ``u_nominal`` use.
    metadata : JSON-ready: what it was trained from.
    """

    envelope: Envelope
    weights: np.ndarray
    nominal_parameters: dict[str, float]
    sign_smoothing: float = 0.0
    margin: float = DEFAULT_MARGIN
    fade: float = DEFAULT_FADE
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        w = np.array(self.weights, float)
        n = len(self.envelope.inputs)
        if tuple(self.envelope.inputs) != FEATURES:
            raise ResidualError(f"the inputs must be {FEATURES}, got {self.envelope.inputs}")
        if w.ndim != 3 or w.shape[:2] != (2, n) or w.shape[2] < 2 or not np.all(np.isfinite(w)):
            raise ResidualError(f"weights must be finite, shape (2, {n}, units >= 2), got {w.shape}")
        if not (math.isfinite(self.fade) and self.fade > 0):
            raise ResidualError(f"fade = {self.fade!r}: must be a finite number > 0")
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise ResidualError(f"margin = {self.margin!r}: must be a finite number >= 0")
        w.setflags(write=False)
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "nominal_parameters",
                           check_parameters(self.nominal_parameters, where="nominal_parameters"))
        object.__setattr__(self, "metadata", json.loads(json.dumps(self.metadata)))

    @property
    def units(self) -> int:
        return self.weights.shape[2]

    @property
    def nominal(self) -> NominalModel:
        return NominalModel(self.nominal_parameters, sign_smoothing=self.sign_smoothing)

    def features(self, q, qd, qdd) -> np.ndarray:
        """Network inputs (N, 2, 5) along a motion."""
        return features(self.nominal, q, qd, qdd, friction=True)

    def _joint_args(self, j: int) -> list:
        env = self.envelope
        return [self.weights[j].ravel(), env.centre()[j], env.half_range()[j],
                env.support[j].ravel().astype(float), self.margin, self.fade]

    def correction(self, z) -> np.ndarray:
        """The correction c (N, 2) [rad] at network inputs ``z`` (N, 2, 5)."""
        z = np.asarray(z, float)
        n, cells = len(FEATURES), self.envelope.cells
        return np.column_stack([_evaluate(n, self.units, cells, z[:, j, :], *self._joint_args(j))[0]
                                for j in range(2)])

    def gate(self, z) -> np.ndarray:
        """The gate g (N, 2) in [0, 1] at network inputs ``z`` (N, 2, 5)."""
        z = np.asarray(z, float)
        n, cells = len(FEATURES), self.envelope.cells
        return np.column_stack([_evaluate(n, self.units, cells, z[:, j, :], *self._joint_args(j))[1]
                                for j in range(2)])

    def to_dict(self) -> dict:
        return {"format": FILE_FORMAT, "envelope": self.envelope.to_dict(), "weights": self.weights.tolist(),
                "margin": self.margin, "fade": self.fade, "nominal_parameters": dict(sorted(self.nominal_parameters.items())),
                "sign_smoothing": self.sign_smoothing, "metadata": self.metadata}

    @classmethod
    def from_dict(cls, data: dict, *, where: str = "residual network") -> "GatedResidualNetwork":
        if not isinstance(data, dict) or data.get("format") != FILE_FORMAT:
            raise ResidualError(f"{where}: format is {data.get('format') if isinstance(data, dict) else data!r}, "
                                f"expected {FILE_FORMAT!r}")
        try:
            return cls(envelope=Envelope.from_dict(data["envelope"], where=f"{where}: envelope"),
                       weights=np.asarray(data["weights"], float), margin=float(data["margin"]),
                       fade=float(data["fade"]),
                       nominal_parameters=data["nominal_parameters"], sign_smoothing=float(data["sign_smoothing"]),
                       metadata=data.get("metadata", {}))
        except (ContourError, EnvelopeError) as exc:
            raise ResidualError(f"{where}: {exc}") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise ResidualError(f"{where}: malformed residual network: {exc!r}") from None

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_dict(), indent=1, sort_keys=True) + "\n")
        return path

    def with_metadata(self, **entries) -> "GatedResidualNetwork":
        return replace(self, metadata={**self.metadata, **entries})


def zero_network(model: NominalModel, envelope: Envelope, *, units: int = DEFAULT_UNITS,
                 margin: float = DEFAULT_MARGIN, fade: float = DEFAULT_FADE,
                 metadata: dict | None = None) -> GatedResidualNetwork:
    """A network whose correction is zero: the nominal inverse alone."""
    return GatedResidualNetwork(envelope=envelope, weights=np.zeros((2, len(FEATURES), units)),
                                nominal_parameters=model.parameters, sign_smoothing=model.sign_smoothing,
                                margin=margin, fade=fade, metadata=dict(metadata or {}))


def fit_residual(model: NominalModel, patterns, *, units: int = DEFAULT_UNITS, margin: float = DEFAULT_MARGIN,
                 fade: float = DEFAULT_FADE, ridge: float = DEFAULT_RIDGE, cells: int | None = None,
                 metadata: dict | None = None):
    """Fit the correction to teaching patterns.

    Parameters
    ----------
    model : the nominal model (features and ``u_nominal``).
    patterns : :class:`pycontrol.learning.fit.TeachingPatterns` of the actual plant (their
        ``u`` the applied command); saturated samples (``valid`` False) are left out.
    units, margin, fade, ridge : see the module docstring.
    cells : envelope cells per input (default :data:`pycontrol.learning.envelope.DEFAULT_CELLS`).

    Returns
    -------
    (network, record): the record has, per joint, the RMS of the residual target and of
    what is left of it on the patterns [rad], and the pattern count.
    """
    from scipy.linalg import LinAlgError, cho_factor, cho_solve

    from pycontrol.learning.envelope import DEFAULT_CELLS

    if not (isinstance(units, int) and units >= 2):
        raise ResidualError(f"units = {units!r}: must be an integer >= 2")
    if not (math.isfinite(ridge) and ridge > 0):
        raise ResidualError(f"ridge = {ridge!r}: must be a finite number > 0")
    z = features(model, patterns.q, patterns.qd, patterns.qdd, friction=True)
    target = patterns.u - model.inverse(patterns.q, patterns.qd, patterns.qdd)["u"]
    try:
        envelope = Envelope.of(z, FEATURES, t=patterns.t, valid=patterns.valid, cells=cells or DEFAULT_CELLS)
    except EnvelopeError as exc:
        raise ResidualError(f"teaching patterns: {exc}") from None
    start = zero_network(model, envelope, units=units, margin=margin, fade=fade, metadata=metadata)
    weights, record = np.zeros(start.weights.shape), {"joints": []}
    for j in range(2):
        rows = np.flatnonzero(patterns.valid[:, j])
        _, _, basis = _evaluate(len(FEATURES), units, envelope.cells, z[rows, j, :], *start._joint_args(j))
        y = target[rows, j]
        normal = basis.T @ basis + ridge * len(rows) * np.eye(basis.shape[1])
        try:
            w = cho_solve(cho_factor(normal), basis.T @ y)
        except LinAlgError as exc:
            raise ResidualError(f"joint {j + 1}: the residual fit's normal equations are singular: {exc}") from None
        if not np.all(np.isfinite(w)):
            raise ResidualError(f"joint {j + 1}: the residual fit gave non-finite weights")
        weights[j] = w.reshape(len(FEATURES), units)
        record["joints"].append({"patterns": int(len(rows)), "rms_target": float(np.sqrt(np.mean(y ** 2))),
                                 "rms_left": float(np.sqrt(np.mean((basis @ w - y) ** 2)))})
    return replace(start, weights=weights), record


def load_residual_network(path: str | Path) -> GatedResidualNetwork:
    """Read a network written by :meth:`GatedResidualNetwork.save`."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise ResidualError(f"{path}: cannot read: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ResidualError(f"{path}: not JSON: {exc}") from None
    return GatedResidualNetwork.from_dict(data, where=str(path))
