"""The Gaussian network controller of eq. 16, its appendix initialization, save and load.

One network per joint j maps the input vector ``Z_j = [q_j, qd_j, qdd_j, i_j, f_j]``
(the desired motion and the nominal model's interference ``i`` and friction ``f``
features, :func:`features`) to the position command ``u_j`` [rad]::

    u_j(Z) = sum_i w_i exp(-d_i / 2)
    d_i    = sum_t sum_k h_i[t, k] (Z_t - mu_i[t]) (Z_k - mu_i[k]) / (sigma_i[t] sigma_i[k])

with, per unit i, a mean ``mu_i`` (n,), a deviation ``sigma_i`` (n,) > 0, a symmetric
correlation matrix ``h_i`` (n, n) and an output weight ``w_i``. The paper's network ("FC",
friction compensation) has n = 5 inputs and 10 units; the "NFC" network has no friction
input (n = 4, 8 units).

Initialization (appendix A.1-A.4): two units per input element e, with
``mu[e] = +Z_max[e]`` and ``-Z_max[e]``, ``sigma[e] = 0.57 Z_max[e]``, ``w = +w_e, -w_e``
with ``w_e = 0.57^2 a_e Z_max[e] exp(1 / (2 0.57^2)) / 2`` (A.4), ``a_e`` the coefficient
of element e in eq. 12 (:meth:`pycontrol.model.dynamics.NominalModel.linear_coefficients`); in
every other element o the unit is neutral: ``mu[o] = 0``, ``sigma[o]`` large
(:data:`NEUTRAL_SIGMA_RATIO` x Z_max[o]) and ``h = I``. Each pair then reproduces
``a_e z_e`` near ``z_e = 0`` and its sum is eq. 12 (see :func:`linearization_error`).

Choice of Z_max (the issue leaves it open; :func:`choose_z_max`): the appendix wants
``phi(z) ~ a z`` inside ``|z| < Z_max`` and ``phi -> 0`` outside. The pair's relative
error is ``0.0399 (z/Z_max)^2 - 0.498 (z/Z_max)^4 + ...`` (:func:`linearization_error`;
0.57 is just below 1/sqrt(3), which would cancel the quadratic term), so a Z_max close to
the data range makes the initial network a poor inverse, while a Z_max far beyond it
means the output never "falls to zero" where the arm operates (it falls below 1 % of
``a Z_max`` only beyond ``|z| ~ 3 Z_max``). On Table 1's cases (``bench/zmax.py``
measures ``ratio = Z_max / max|z|`` of the training trajectory against the Cartesian
E_rms on the 2 cm circle) the untrained error falls as ratio^-2, and the trained error
reaches its plateau at a ratio of 20: below it the fits stall or end far from it. We
choose ``Z_max = 20 x max|z|`` (:data:`DEFAULT_Z_MAX_RATIO`): the smallest ratio on the
accuracy plateau, so the network still limits its output, though only at ~60x the
operating range; the appendix's limiting as a safety device is replaced by an explicit
check (:class:`pycontrol.control.controllers.GnnController` refuses inputs beyond Z_max).

Files: :meth:`GaussianNetwork.save` writes JSON, not .npz: the network is ~500 numbers,
JSON keeps the scenario and nominal parameters it was trained for in the same readable
file, float64 values round-trip exactly (Python writes the shortest repr), and the
bytes are deterministic for a given training (npz is a zip with member timestamps).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from functools import lru_cache

import casadi as ca
import numpy as np

from pycontrol.model.dynamics import NominalModel, check_parameters
from pycontrol.errors import ContourError
from pycontrol.learning.artifact import Artifact

#: Input elements of the FC network, in eq. 16's order; the NFC network drops ``f``.
FEATURES = ("q", "qd", "qdd", "i", "f")
#: Units of the input elements (for messages and reports).
FEATURE_UNITS = {"q": "rad", "qd": "rad/s", "qdd": "rad/s2", "i": "N.m", "f": "N.m"}
#: Units per input element at initialization (appendix: one two-unit sub-network each).
UNITS_PER_FEATURE = 2
#: sigma = 0.57 Z_max (A.3).
SIGMA_RATIO = 0.57
#: The appendix's "large positive constant" for the neutral deviations, as a multiple of
#: that element's Z_max: the neutral factor exp(-z^2 / 2 sigma^2) then differs from 1 by
#: less than 5e-7 inside |z| < Z_max.
NEUTRAL_SIGMA_RATIO = 1.0e3
#: Default Z_max as a multiple of the largest |z| over the operating data (see module doc).
DEFAULT_Z_MAX_RATIO = 20.0
#: File format tag written into saved networks.
FILE_FORMAT = "pycontrol.learning.network/1"


class GnnError(ContourError):
    """A network is malformed, gets bad input, or a file cannot be read as a network."""


def appendix_weight(a, z_max):
    """Output weight w of eq. A.4 for coefficient ``a`` and range ``z_max`` (same shapes)."""
    s2 = SIGMA_RATIO ** 2
    return s2 * np.asarray(a, float) * np.asarray(z_max, float) * math.exp(1.0 / (2.0 * s2)) / 2.0


def subnetwork(z, *, a: float, z_max: float):
    """The appendix's two-unit sub-network phi(z) (A.1 with A.3-A.4), for checking A.2.

    Parameters
    ----------
    z : array_like, the input element (any shape).
    a, z_max : the eq. 12 coefficient and the range.
    """
    z = np.asarray(z, float)
    w = appendix_weight(a, z_max)
    s = SIGMA_RATIO * z_max
    return w * (np.exp(-(z - z_max) ** 2 / (2 * s * s)) - np.exp(-(z + z_max) ** 2 / (2 * s * s)))


def linearization_error(x):
    """Relative error ``phi(z) / (a z) - 1`` of the sub-network at ``x = z / Z_max``.

    Exact expression (independent of a and Z_max): with ``c = 1 / 0.57^2``,
    ``phi(z) / (a z) = exp(-c x^2 / 2) sinh(c x) / (c x)``; for small x it is
    ``(c^2/6 - c/2) x^2 + (c^4/120 - c^3/12 + c^2/8) x^4 + ... = 0.0399 x^2 - 0.498 x^4 + ...``.
    """
    x = np.asarray(x, float)
    c = 1.0 / SIGMA_RATIO ** 2
    safe = np.where(x == 0, 1.0, x)
    return np.where(x == 0, 0.0, np.exp(-c * safe * safe / 2) * np.sinh(c * safe) / (c * safe) - 1.0)


@lru_cache(maxsize=None)
def _vech_index(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.tril_indices(n)


def vech(m: np.ndarray) -> np.ndarray:
    """Lower triangle (with diagonal) of a symmetric (n, n) matrix, row by row."""
    rows, cols = _vech_index(m.shape[-1])
    return m[..., rows, cols]


def unvech(v: np.ndarray, n: int) -> np.ndarray:
    """Inverse of :func:`vech`: the symmetric (n, n) matrix (batched over leading axes)."""
    rows, cols = _vech_index(n)
    m = np.zeros(v.shape[:-1] + (n, n))
    m[..., rows, cols] = v
    m[..., cols, rows] = v
    return m


@dataclass(frozen=True)
class JointNetwork:
    """The Gaussian potential function units of one joint (eq. 16).

    Attributes
    ----------
    mu : (U, n) means, in the input elements' units.
    sigma : (U, n) deviations > 0, same units.
    h : (U, n, n) symmetric positive semi-definite correlation matrices.
    w : (U,) output weights [rad].
    """

    mu: np.ndarray
    sigma: np.ndarray
    h: np.ndarray
    w: np.ndarray

    def __post_init__(self):
        mu, sigma, h, w = (np.array(a, dtype=float) for a in (self.mu, self.sigma, self.h, self.w))
        problems = []
        if mu.ndim != 2:
            raise GnnError(f"mu must be (units, inputs), got shape {mu.shape}")
        u, n = mu.shape
        for name, arr, shape in (("sigma", sigma, (u, n)), ("h", h, (u, n, n)), ("w", w, (u,))):
            if arr.shape != shape:
                problems.append(f"{name} must have shape {shape}, got {arr.shape}")
        if problems:
            raise GnnError("; ".join(problems))
        for name, arr in (("mu", mu), ("sigma", sigma), ("h", h), ("w", w)):
            bad = np.argwhere(~np.isfinite(arr))
            if bad.size:
                problems.append(f"{name} has non-finite entries at {bad[:5].tolist()}")
        if not problems:
            bad = np.argwhere(sigma <= 0)
            if bad.size:
                problems.append(f"sigma must be > 0; not at (unit, input) {bad[:5].tolist()}")
            asym = np.abs(h - np.swapaxes(h, 1, 2)).max(axis=(1, 2))
            if np.any(asym > 1e-12 * np.maximum(1.0, np.abs(h).max(axis=(1, 2)))):
                problems.append(f"h is not symmetric in unit(s) {np.flatnonzero(asym > 1e-12).tolist()}")
            else:
                eig = np.linalg.eigvalsh(h).min(axis=1)
                scale = np.abs(h).max(axis=(1, 2))
                bad_units = np.flatnonzero(eig < -1e-10 * scale)
                if bad_units.size:
                    problems.append(f"h is indefinite in unit(s) {bad_units.tolist()} "
                                    f"(smallest eigenvalues {eig[bad_units].tolist()})")
        if problems:
            raise GnnError("; ".join(problems))
        for name, arr in (("mu", mu), ("sigma", sigma), ("h", h), ("w", w)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def n_units(self) -> int:
        return self.mu.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.mu.shape[1]

    def theta(self) -> np.ndarray:
        """Parameters in the paper's layout: per unit ``[mu (n), sigma (n), vech(h), w]``
        (26 per unit for n = 5), concatenated; shape (U * (2n + n(n+1)/2 + 1),)."""
        return np.concatenate([self.mu, self.sigma, vech(self.h), self.w[:, None]], axis=1).ravel()

    @classmethod
    def from_theta(cls, theta, *, n_units: int, n_inputs: int) -> "JointNetwork":
        """Inverse of :meth:`theta`."""
        n = n_inputs
        per = 2 * n + n * (n + 1) // 2 + 1
        theta = np.asarray(theta, float)
        if theta.shape != (n_units * per,):
            raise GnnError(f"theta must have {n_units * per} entries for {n_units} units of "
                           f"{n} inputs, got shape {theta.shape}")
        t = theta.reshape(n_units, per)
        return cls(mu=t[:, :n], sigma=t[:, n:2 * n], h=unvech(t[:, 2 * n:per - 1], n), w=t[:, -1])


@lru_cache(maxsize=None)
def joint_function(n_units: int, n_inputs: int) -> ca.Function:
    """CasADi function ``(z (n,), theta) -> u`` of one joint's network, eq. 16, with
    ``theta`` in the layout of :meth:`JointNetwork.theta`."""
    n = n_inputs
    per = 2 * n + n * (n + 1) // 2 + 1
    z = ca.SX.sym("z", n)
    theta = ca.SX.sym("theta", n_units * per)
    rows, cols = _vech_index(n)
    u = 0
    for i in range(n_units):
        t = theta[i * per:(i + 1) * per]
        mu, sigma, hv, w = t[:n], t[n:2 * n], t[2 * n:per - 1], t[per - 1]
        h = ca.SX(n, n)
        for k, (r, c) in enumerate(zip(rows, cols)):
            h[r, c] = hv[k]
            h[c, r] = hv[k]
        rs = (z - mu) / sigma
        d = ca.mtimes([rs.T, h, rs])
        u = u + w * ca.exp(-d / 2)
    return ca.Function("gnn_joint", [z, theta], [u], ["z", "theta"], ["u"])


def features(nominal: NominalModel, q, qd, qdd, *, friction: bool = True) -> np.ndarray:
    """The network inputs Z along a motion.

    Parameters
    ----------
    nominal : the nominal model that computes the interference and friction features.
    q, qd, qdd : (N, 2) joint angle [rad], velocity [rad/s], acceleration [rad/s^2].
    friction : include ``f`` (FC network, 5 inputs) or not (NFC, 4 inputs).

    Returns
    -------
    (N, 2, n): ``Z[k, j] = [q_j, qd_j, qdd_j, i_j(, f_j)]`` for joint j at sample k.
    """
    q, qd, qdd = (np.atleast_2d(np.asarray(a, float)) for a in (q, qd, qdd))
    for name, arr in (("q", q), ("qd", qd), ("qdd", qdd)):
        if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape != q.shape:
            raise GnnError(f"{name} must be (N, 2) like q {q.shape}, got {arr.shape}")
        bad = np.argwhere(~np.isfinite(arr))
        if bad.size:
            raise GnnError(f"{name} has non-finite values at (sample, joint) {bad[:5].tolist()}")
    nid = nominal.inverse(q, qd, qdd)
    cols = [q, qd, qdd, nid["interference"]] + ([nid["friction"]] if friction else [])
    return np.stack(cols, axis=2)


def choose_z_max(z, *, ratio: float = DEFAULT_Z_MAX_RATIO) -> np.ndarray:
    """Z_max per joint and input element: ``ratio`` x the largest |z| in the operating data.

    Parameters
    ----------
    z : (N, 2, n) network inputs over the operating range (e.g. the training trajectory).
    ratio : Z_max / max|z|; the trade-off is described in the module docstring.

    Returns
    -------
    (2, n) array.
    """
    z = np.asarray(z, float)
    if z.ndim != 3 or z.shape[1] != 2:
        raise GnnError(f"z must be (N, 2, n), got shape {z.shape}")
    if not (math.isfinite(ratio) and ratio > 0):
        raise GnnError(f"ratio = {ratio!r}: must be a finite number > 0")
    peak = np.abs(z).max(axis=0)
    zero = np.argwhere(peak == 0)
    if zero.size:
        names = FEATURES[:z.shape[2]]
        raise GnnError("cannot scale Z_max: input(s) " + ", ".join(
            f"{names[e]} of joint {j + 1}" for j, e in zero) + " are zero on the whole operating "
            "range (use the NFC network when there is no friction)")
    return ratio * peak


@dataclass(frozen=True)
class GaussianNetwork(Artifact):
    """The two per-joint networks with everything needed to use them.

    Attributes
    ----------
    joints : one :class:`JointNetwork` per joint.
    inputs : input element names, :data:`FEATURES` (FC) or its first four (NFC).
    z_max : (2, n) the Z_max each joint's network was initialized with (input scales).
    nominal_parameters : the nominal model (FMU parameter names) the features use.
    sign_smoothing : Coulomb ``sgn`` regularization of the friction feature [rad/s]
        (0 = the paper's exact sgn).
    metadata : free-form, JSON-serializable: the scenario it was trained for, the
        training record, the seed.
    """

    FORMAT = FILE_FORMAT
    KIND = "Gaussian network"

    joints: tuple[JointNetwork, JointNetwork]
    inputs: tuple[str, ...]
    z_max: np.ndarray
    nominal_parameters: dict[str, float]
    sign_smoothing: float = 0.0
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        inputs = tuple(self.inputs)
        if inputs not in (FEATURES, FEATURES[:4]):
            raise GnnError(f"inputs must be {FEATURES} (FC) or {FEATURES[:4]} (NFC), got {inputs}")
        if len(self.joints) != 2:
            raise GnnError(f"need one network per joint (2), got {len(self.joints)}")
        for j, net in enumerate(self.joints):
            if net.n_inputs != len(inputs):
                raise GnnError(f"joint {j + 1} network has {net.n_inputs} inputs, expected {len(inputs)}")
        z_max = np.array(self.z_max, float)
        if z_max.shape != (2, len(inputs)) or not np.all(np.isfinite(z_max)) or np.any(z_max <= 0):
            raise GnnError(f"z_max must be (2, {len(inputs)}) finite and > 0, got {z_max!r}")
        z_max.setflags(write=False)
        object.__setattr__(self, "inputs", inputs)
        object.__setattr__(self, "z_max", z_max)
        object.__setattr__(self, "nominal_parameters",
                           check_parameters(self.nominal_parameters, where="nominal_parameters"))
        object.__setattr__(self, "metadata", json.loads(json.dumps(self.metadata)))

    @property
    def friction(self) -> bool:
        """True for the FC network (friction input), False for NFC."""
        return "f" in self.inputs

    @property
    def nominal(self) -> NominalModel:
        """The nominal model that computes this network's interference/friction inputs."""
        return NominalModel(self.nominal_parameters, sign_smoothing=self.sign_smoothing)

    def with_joints(self, joints, **metadata) -> "GaussianNetwork":
        """A copy with new unit parameters and metadata entries added or replaced."""
        return replace(self, joints=tuple(joints), metadata={**self.metadata, **metadata})

    def features(self, q, qd, qdd) -> np.ndarray:
        """Network inputs (N, 2, n) along a motion (see :func:`features`)."""
        return features(self.nominal, q, qd, qdd, friction=self.friction)

    def evaluate(self, z) -> np.ndarray:
        """Eq. 16 on inputs ``z`` (N, 2, n); returns u (N, 2) [rad]."""
        z = np.asarray(z, float)
        if z.ndim != 3 or z.shape[1:] != (2, len(self.inputs)):
            raise GnnError(f"z must be (N, 2, {len(self.inputs)}), got shape {z.shape}")
        out = np.empty(z.shape[:2])
        for j, net in enumerate(self.joints):
            # (n, N) input: CasADi evaluates column by column (a map(N) costs more to build)
            f = joint_function(net.n_units, net.n_inputs)
            out[:, j] = np.asarray(f(z[:, j, :].T, net.theta())).ravel()
        return out

    def command(self, q, qd, qdd) -> np.ndarray:
        """The command u (N, 2) [rad] for a desired motion q, qd, qdd (N, 2)."""
        return self.evaluate(self.features(q, qd, qdd))

    def to_dict(self) -> dict:
        """JSON-ready description (lists of floats)."""
        return {
            "format": FILE_FORMAT,
            "inputs": list(self.inputs),
            "z_max": self.z_max.tolist(),
            "nominal_parameters": dict(sorted(self.nominal_parameters.items())),
            "sign_smoothing": self.sign_smoothing,
            "metadata": self.metadata,
            "joints": [{"mu": n.mu.tolist(), "sigma": n.sigma.tolist(), "h": n.h.tolist(),
                        "w": n.w.tolist()} for n in self.joints],
        }

    def coverage(self, motion):
        """The coverage of ``motion`` by the envelope its training recorded
        (``metadata["envelope"]``), or None (the untrained network, an older file)."""
        from pycontrol.learning.envelope import Envelope

        if "envelope" not in self.metadata:
            return None
        envelope = Envelope.from_dict(self.metadata["envelope"])
        return envelope.coverage(self.features(motion.q, motion.qd, motion.qdd))

    @classmethod
    def from_dict(cls, data: dict, *, where: str = "network") -> "GaussianNetwork":
        """Inverse of :meth:`to_dict`; every problem is reported with ``where``."""
        if not isinstance(data, dict):
            raise GnnError(f"{where}: expected a JSON object")
        if data.get("format") != FILE_FORMAT:
            raise GnnError(f"{where}: format is {data.get('format')!r}, expected {FILE_FORMAT!r}")
        missing = [k for k in ("inputs", "z_max", "nominal_parameters", "sign_smoothing", "joints")
                   if k not in data]
        if missing:
            raise GnnError(f"{where}: missing key(s) {missing}")
        try:
            joints = tuple(JointNetwork(**{k: np.asarray(j[k], float) for k in ("mu", "sigma", "h", "w")})
                           for j in data["joints"])
            return cls(joints=joints, inputs=tuple(data["inputs"]), z_max=np.asarray(data["z_max"], float),
                       nominal_parameters=data["nominal_parameters"],
                       sign_smoothing=float(data["sign_smoothing"]), metadata=data.get("metadata", {}))
        except ContourError as exc:  # GnnError, or the nominal parameters' ParameterError
            raise GnnError(f"{where}: {exc}") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise GnnError(f"{where}: malformed network: {exc!r}") from None


def initial_network(nominal: NominalModel, z_max, *, friction: bool = True,
                    coefficients=None, metadata: dict | None = None) -> GaussianNetwork:
    """The appendix's initial network (A.1-A.4) for a nominal model.

    Parameters
    ----------
    nominal : the nominal model; its eq. 12 coefficients give the weights (A.4) and it
        computes the interference/friction inputs.
    z_max : (2, n) the range of each input element per joint (:func:`choose_z_max`).
    friction : FC (5 inputs, 10 units) or NFC (4 inputs, 8 units).
    coefficients : (2, n) the ``a`` of A.4 per joint and element; default the eq. 12
        coefficients of ``nominal`` (zeros give a network whose output is 0, the start of a
        residual network).
    metadata : stored with the network.
    """
    n = len(FEATURES) if friction else len(FEATURES) - 1
    z_max = np.asarray(z_max, float)
    if z_max.shape != (2, n) or not np.all(np.isfinite(z_max)) or np.any(z_max <= 0):
        raise GnnError(f"z_max must be (2, {n}) finite and > 0, got {z_max!r}")
    coefficients = (nominal.linear_coefficients()[:, :n] if coefficients is None
                    else np.asarray(coefficients, float))
    if coefficients.shape != (2, n) or not np.all(np.isfinite(coefficients)):
        raise GnnError(f"coefficients must be (2, {n}) finite, got {coefficients!r}")
    joints = []
    for j in range(2):
        units = UNITS_PER_FEATURE * n
        mu = np.zeros((units, n))
        sigma = np.tile(NEUTRAL_SIGMA_RATIO * z_max[j], (units, 1))
        w = np.empty(units)
        for e in range(n):
            for s, sign in enumerate((1.0, -1.0)):
                i = UNITS_PER_FEATURE * e + s
                mu[i, e] = sign * z_max[j, e]
                sigma[i, e] = SIGMA_RATIO * z_max[j, e]
                w[i] = sign * appendix_weight(coefficients[j, e], z_max[j, e])
        joints.append(JointNetwork(mu=mu, sigma=sigma, h=np.tile(np.eye(n), (units, 1, 1)), w=w))
    return GaussianNetwork(joints=tuple(joints), inputs=FEATURES[:n], z_max=z_max,
                           nominal_parameters=nominal.parameters,
                           sign_smoothing=nominal.sign_smoothing, metadata=dict(metadata or {}))
