"""The training stage: a trained network as a pure function of its inputs, cached by content.

A learned controller asks the runner for a network by a :class:`TrainingRequest`: the
network recipe (:class:`pycontrol.experiment.registry.NetworkRecipe`), the controller's
nominal model, the training motion, the training plan (method, rounds, Z_max ratio,
seed), the actual plant (the FMU's bytes, its parameters), the hold period, hold rule and
FMU interface, and the version of the code that trains (a hash of its sources and of the
numerical libraries). :meth:`TrainingRequest.key` hashes all of them: the same key means
the same network, bit for bit, so :func:`train` looks it up in the cache
(:class:`pycontrol.cache.Cache`, entries ``networks/<key>``) before training, and the
networks a run writes are identical whether they came from the cache or not.

Teaching patterns are a stage of their own (entries ``patterns/<start key>``): round 0's
patterns depend only on the starting network (the appendix initialization for the
recipe's inputs), the motion and the plant, not on how they are fitted, so fits that start
alike (``gnn_fc`` and ``gnn_fc_cholesky``) drive the plant once.
"""

from __future__ import annotations

import hashlib
import io
import time
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np

from pycontrol.cache import Cache, digest
from pycontrol.experiment.registry import NetworkRecipe
from pycontrol.learning.fit import TeachingPatterns
from pycontrol.learning.network import GaussianNetwork, choose_z_max, features, initial_network
from pycontrol.model.dynamics import NominalModel

#: Packages whose code decides what a training produces (hashed into every key).
TRAINING_CODE = ("pycontrol.model", "pycontrol.motion", "pycontrol.learning", "pycontrol.control")
#: The fit's option that drops low-speed patterns for an exact-sgn network, as a multiple
#: of the plant's Coulomb smoothing velocity (see :func:`pycontrol.learning.fit.fit`).
EXACT_SIGN_MIN_SPEED = 5.0


@lru_cache(maxsize=1)
def training_code_version() -> str:
    """SHA-256 of the training code's sources (:data:`TRAINING_CODE`, this module) and the
    versions of the numerical libraries it runs on."""
    import casadi
    import numpy
    import scipy

    h = hashlib.sha256(f"casadi {casadi.__version__} numpy {numpy.__version__} scipy {scipy.__version__}"
                       .encode())
    root = Path(__file__).resolve().parent.parent
    files = [Path(__file__).resolve()]
    for package in TRAINING_CODE:
        files += sorted((root / package.split(".", 1)[1]).rglob("*.py"))
    for path in files:
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


@dataclass(frozen=True)
class TrainingRequest:
    """Everything a trained network depends on.

    Attributes
    ----------
    recipe : which network and how it is fitted.
    model : the controller's nominal model (its features, its initialization).
    trajectory : the training motion (:class:`pycontrol.motion.trajectory.Trajectory`).
    motion : a JSON description that identifies ``trajectory`` (path table, file digests,
        time law); it is what the key sees of the motion.
    plan : ``{"method", "rounds", "z_max_ratio", "seed"}`` of the scenario's ``[training]``.
    params : FMU parameters of the actual plant.
    fmu_digest : SHA-256 of the plant FMU's bytes.
    hold, hold_rule, interface : command period [s], hold rule, FMU interface.
    """

    recipe: NetworkRecipe
    model: NominalModel
    trajectory: object = field(repr=False, compare=False)
    motion: dict = field(default_factory=dict)
    plan: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)
    fmu_digest: str = ""
    hold: float = 1e-3
    hold_rule: str = "average"
    interface: str = "CoSimulation"

    @property
    def start_model(self) -> NominalModel:
        """The model the network's features use (exact sgn for an exact-sign recipe)."""
        return replace(self.model, sign_smoothing=0.0) if self.recipe.exact_sign else self.model

    def inputs(self) -> dict:
        """The request as JSON: what :meth:`key` hashes and what a saved network records."""
        return {"recipe": self.recipe.to_dict(),
                "nominal": {"parameters": dict(sorted(self.model.parameters.items())),
                            "sign_smoothing": self.model.sign_smoothing},
                "motion": self.motion, "plan": self.plan, "plant": dict(sorted(self.params.items())),
                "fmu_sha256": self.fmu_digest,
                "simulation": {"hold": self.hold, "hold_rule": self.hold_rule, "interface": self.interface},
                "code": training_code_version()}

    def key(self) -> str:
        """Cache key of the trained network."""
        return digest(self.inputs())

    def start_key(self) -> str:
        """Cache key of the starting network's round-0 teaching patterns: the inputs
        without those that only the fit uses."""
        inputs = self.inputs()
        inputs["recipe"] = {k: v for k, v in inputs["recipe"].items() if k not in ("parameterization", "trained")}
        inputs["plan"] = {k: v for k, v in inputs["plan"].items() if k == "z_max_ratio"}
        return digest(inputs)


@dataclass
class TrainedNetwork:
    """A training stage's result.

    Attributes
    ----------
    network : the network (with ``metadata["request"]``, the request's inputs, and
        ``metadata["request_key"]``, its key).
    summary : per round, the fit's summary (:meth:`pycontrol.learning.fit.TrainingResult.summary`).
    key : the request's key.
    cached : it came from the cache.
    seconds : wall time of this stage (lookup or training).
    """

    network: GaussianNetwork
    summary: list[dict]
    key: str
    cached: bool = False
    seconds: float = 0.0


def start_network(request: TrainingRequest) -> GaussianNetwork:
    """The appendix initialization for ``request``: Z_max = ``plan.z_max_ratio`` x the range
    of the training motion's network inputs, sampled at the hold period; a residual
    network starts at zero output. Its metadata records the request."""
    recipe, model = request.recipe, request.start_model
    sample = request.trajectory.sample(request.hold)
    z = features(model, sample.q, sample.qd, sample.qdd, friction=recipe.friction)
    z_max = choose_z_max(z, ratio=request.plan.get("z_max_ratio", 20.0))
    metadata = {"request": request.inputs(), "request_key": request.key()}
    coefficients = np.zeros_like(z_max) if recipe.residual else None
    return initial_network(model, z_max, friction=recipe.friction, coefficients=coefficients, metadata=metadata)


def _patterns_to_bytes(patterns: TeachingPatterns) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **{k: getattr(patterns, k) for k in ("t", "q", "qd", "qdd", "u", "valid")},
             source=np.array(patterns.source))
    return buffer.getvalue()


def _patterns_from_file(path: Path) -> TeachingPatterns:
    with np.load(path, allow_pickle=False) as data:
        return TeachingPatterns(**{k: data[k] for k in ("t", "q", "qd", "qdd", "u", "valid")},
                                source=str(data["source"]))


def train(request: TrainingRequest, *, fmu, cache: Cache | None = None, memo: dict | None = None,
          log: Callable[[str], None] | None = None) -> TrainedNetwork:
    """The network ``request`` asks for: from the cache, or trained on the plant and stored.

    Parameters
    ----------
    request : the training request.
    fmu : the open plant :class:`pycontrol.plant.Fmu` (its digest must be the request's).
    cache : where networks and patterns are kept (None: train, keep nothing on disk).
    memo : a dict shared by the requests of one run: round-0 patterns by start key, so
        fits from the same start drive the plant once even without a cache.
    log : callable taking one progress line.
    """
    from pycontrol.control.teaching import collect_patterns, learn

    began = time.perf_counter()
    key = request.key()
    if cache is not None:
        entry = cache.get_json("networks", key, log=log)
        if entry is not None:
            return from_entry(entry, key, where=f"cache entry networks/{key[:16]}", cached=True,
                              seconds=time.perf_counter() - began)
    start = start_network(request)
    if not request.recipe.trained:
        return TrainedNetwork(start, [], key, seconds=time.perf_counter() - began)
    start_key = request.start_key()
    memo = {} if memo is None else memo
    patterns = memo.get(start_key)
    if patterns is None and cache is not None:
        path = cache.get("patterns", start_key, suffix=".npz", log=log)
        patterns = None if path is None else _patterns_from_file(path)
    if patterns is None:
        patterns = collect_patterns(start, request.trajectory, params=request.params, fmu=fmu, dt=request.hold,
                                    hold=request.hold_rule, interface=request.interface,
                                    residual=request.recipe.residual, source="round 0")
        if cache is not None:
            cache.put("patterns", start_key, _patterns_to_bytes(patterns), suffix=".npz",
                      record=request.inputs())
    memo[start_key] = patterns
    plan, recipe = request.plan, request.recipe
    method = plan.get("method", "lm")
    options = {"method": method, "seed": plan.get("seed", 0),
               # the paper's per-pattern descent fits the paper's own parameters
               "parameterization": None if method == "backprop" else recipe.parameterization,
               "min_speed": EXACT_SIGN_MIN_SPEED * request.model.sign_smoothing if recipe.exact_sign else 0.0}
    learned = learn(start, request.trajectory, params=request.params, rounds=plan.get("rounds", 1), fmu=fmu,
                    dt=request.hold, hold=request.hold_rule, interface=request.interface, residual=recipe.residual,
                    first_patterns=patterns, **options)
    trained = TrainedNetwork(learned.network, learned.summary(), key, seconds=time.perf_counter() - began)
    if cache is not None:
        cache.put_json("networks", key, entry_of(trained), record=request.inputs())
    return trained


def entry_of(trained: TrainedNetwork) -> dict:
    """A trained network as JSON (what the cache stores and sweep tasks pass on):
    ``{"network": ..., "summary": ...}``."""
    return {"network": trained.network.to_dict(), "summary": trained.summary}


def from_entry(entry: dict, key: str, *, where: str, cached: bool = False, seconds: float = 0.0) -> TrainedNetwork:
    """Inverse of :func:`entry_of`; a malformed network is refused naming ``where``."""
    network = GaussianNetwork.from_dict(entry["network"], where=where)
    return TrainedNetwork(network, entry["summary"], key, cached=cached, seconds=seconds)
