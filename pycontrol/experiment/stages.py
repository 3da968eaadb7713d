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

from pycontrol.cache import Cache, digest, locked
from pycontrol.experiment.registry import NetworkRecipe
from pycontrol.learning.artifact import Artifact
from pycontrol.learning.envelope import Envelope
from pycontrol.learning.patterns import TeachingPatterns
from pycontrol.learning.network import GaussianNetwork, choose_z_max, features, initial_network
from pycontrol.model.dynamics import NominalModel

#: Packages whose code decides what a training produces (hashed into every key).
TRAINING_CODE = ("pycontrol.model", "pycontrol.motion", "pycontrol.learning", "pycontrol.control")
#: The fit's option that drops low-speed patterns for an exact-sgn network, as a multiple
#: of the plant's Coulomb smoothing velocity (see :func:`pycontrol.learning.training.fit`).
EXACT_SIGN_MIN_SPEED = 5.0


@lru_cache(maxsize=1)
def training_code_version() -> str:
    """SHA-256 of the training code's sources (:data:`TRAINING_CODE`, this module), of the
    Modelica source the controllers' model is derived from (and the code deriving it),
    and the versions of the numerical libraries it runs on."""
    import casadi
    import numpy
    import scipy

    h = hashlib.sha256(f"casadi {casadi.__version__} numpy {numpy.__version__} scipy {scipy.__version__}"
                       .encode())
    root = Path(__file__).resolve().parent.parent
    files = [Path(__file__).resolve(), root / "plant" / "modelica.py",
             *sorted((root / "data" / "modelica").rglob("*.mo"))]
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
    trajectories : the training motions (:class:`pycontrol.motion.trajectory.Trajectory`).
    logs : CSV logs of the arm whose samples are the teaching patterns instead (none: drive
        the training motions); their columns, units and identification in ``plan``.
    motions : per motion, a JSON description that identifies it (path table, file
        digests, time law); it is what the key sees of the motions.
    plan : ``{"method", "rounds", "z_max_ratio", "seed", "units"}`` of the scenario's ``[training]``.
    params : FMU parameters of the actual plant.
    fmu_digest : SHA-256 of the plant FMU's bytes.
    hold, hold_rule, interface : command period [s], hold rule, FMU interface.
    """

    recipe: NetworkRecipe
    model: NominalModel
    trajectories: tuple = field(default=(), repr=False, compare=False)
    logs: tuple = ()
    motions: tuple = ()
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
                "motions": list(self.motions), "plan": self.plan, "plant": dict(sorted(self.params.items())),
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
        if self.recipe.form == "identified":  # the same round-0 patterns as the gated network's
            inputs["recipe"]["form"] = "gated"
        starts_with = ("z_max_ratio",) if self.recipe.form == "paper" else ()
        inputs["plan"] = {k: v for k, v in inputs["plan"].items() if k in starts_with}
        return digest(inputs)


@dataclass
class TrainedNetwork:
    """A training stage's result.

    Attributes
    ----------
    network : the network, a :class:`~pycontrol.learning.network.GaussianNetwork` or a
        :class:`~pycontrol.learning.residual.GatedResidualNetwork` (with ``metadata["request"]``, the request's inputs, and
        ``metadata["request_key"]``, its key).
    summary : per round, the fit's summary (:meth:`pycontrol.learning.training.TrainingResult.summary`).
    key : the request's key.
    cached : it came from the cache.
    seconds : wall time of this stage (lookup or training).
    """

    network: Artifact
    summary: list[dict]
    key: str
    cached: bool = False
    seconds: float = 0.0


def start_network(request: TrainingRequest, log_patterns: TeachingPatterns | None = None) -> GaussianNetwork:
    """The appendix initialization for a paper-form ``request``: Z_max =
    ``plan.z_max_ratio`` x the range of the training motions' network inputs, sampled at the
    hold period (or of a log's patterns); a residual network starts at zero output. Its
    metadata records the request."""
    recipe, model = request.recipe, request.start_model
    samples = [motion.sample(request.hold) for motion in request.trajectories] if log_patterns is None \
        else [log_patterns]
    z = np.concatenate([features(model, s.q, s.qd, s.qdd, friction=recipe.friction) for s in samples])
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
          log: Callable[[str], None] | None = None, label: str = "a network") -> TrainedNetwork:
    """The network ``request`` asks for: from the cache, or trained on the plant and stored.

    Parameters
    ----------
    request : the training request.
    fmu : the open plant :class:`pycontrol.plant.Fmu` (its digest must be the request's).
    cache : where networks and patterns are kept (None: train, keep nothing on disk).
    memo : a dict shared by the requests of one run: round-0 patterns by start key, so
        fits from the same start drive the plant once even without a cache.
    log : callable taking one progress line (``training <label>`` when it trains).
    label : what is trained, for ``log``.

    Notes
    -----
    Runs that need the same network at once (processes sharing ``cache``: ``pycontrol
    table1``'s workers, pytest-xdist, Dask workers on one machine) train it once: the
    entry's lock (:meth:`pycontrol.cache.Cache.lock`) is held while it is looked up and
    trained, the patterns' lock while they are collected.
    """
    with locked(cache, "networks", request.key()):
        return _train(request, fmu=fmu, cache=cache, memo=memo, log=log, label=label)


def _train(request: TrainingRequest, *, fmu, cache: Cache | None, memo: dict | None, log, label: str
           ) -> TrainedNetwork:
    began = time.perf_counter()
    key = request.key()
    recipe, plan = request.recipe, request.plan
    gated = recipe.form in ("gated", "identified")  # both start from the nominal inverse's patterns
    if cache is not None:
        entry = cache.get_json("networks", key, log=log)
        if entry is not None:
            return from_entry(entry, key, where=f"cache entry networks/{key[:16]}", cached=True,
                              seconds=time.perf_counter() - began)
    from pycontrol.control import controllers as ctl

    if log and recipe.trained:
        log(f"training {label}")
    log_patterns, identify_part, judge = None, None, None
    if request.logs:  # the logs' samples are round 0's patterns
        from pycontrol.learning.logs import read_logs
        from pycontrol.learning.output_error import log_identification, log_patterns as patterns_of_logs

        samples = read_logs(request.logs, columns=request.plan.get("log_columns"), units=request.plan.get("log_units"))
        tau_max = (request.params["tau_max1"], request.params["tau_max2"])
        log_patterns, hot = patterns_of_logs(request.model, samples, tau_max)
        if log and hot:
            log(f"training from logs: {hot} patterns left out where the servo's demanded torque reaches its limit")
        identify_part, judge = log_identification(request.model, samples, tau_max=tau_max,
                                                  method=request.plan.get("identification", "output_error"), log=log)
    metadata = {"request": request.inputs(), "request_key": key}
    # the fitting modules (SciPy's optimizers among them) only where something is fitted
    if gated:
        from pycontrol.learning.grounded import fit_grounded, identified_model

        model = request.model
        start = None
        motions = len(request.logs) if request.logs else max(len(request.trajectories), 1)

        def controller_for(net):
            if net is None:
                return ctl.NominalInverse(model)
            return ctl.NominalInverse(net.model) if recipe.form == "identified" else ctl.GatedResidualGnn(net)

        def refit(net, patterns):
            if recipe.form == "identified":
                identified = identified_model(model, patterns, motions=motions, metadata=metadata, log=log,
                                              identify_part=identify_part, judge=judge)
                return identified, {"identification": identified.to_dict()}
            return fit_grounded(model, patterns, motions=motions, units=plan.get("units", 40),
                                metadata=metadata, log=log, identify_part=identify_part, judge=judge)
        residual_of = None
    else:
        start = start_network(request, log_patterns)
        if not recipe.trained:
            return TrainedNetwork(start, [], key, seconds=time.perf_counter() - began)
        from pycontrol.learning.training import fit

        method = plan.get("method", "lm")
        options = {"method": method, "seed": plan.get("seed", 0),
                   # the paper's per-pattern descent fits the paper's own parameters
                   "parameterization": None if method == "backprop" else recipe.parameterization,
                   "min_speed": EXACT_SIGN_MIN_SPEED * request.model.sign_smoothing if recipe.exact_sign else 0.0}
        kind = ctl.ResidualGnn if recipe.residual else ctl.GnnController

        def controller_for(net):
            return kind(network=net)

        def refit(net, patterns):
            result = fit(net, patterns, **options)
            return result.network, result.summary()
        residual_of = start.nominal if recipe.residual else None
    if log_patterns is not None:  # fit the log's patterns, drive nothing
        network, record = refit(start, log_patterns)
        trained = TrainedNetwork(network, [record], key, seconds=time.perf_counter() - began)
        if cache is not None:
            cache.put_json("networks", key, entry_of(trained), record=request.inputs())
        return trained
    from pycontrol.control.teaching import collect_patterns, teach

    start_key = request.start_key()
    memo = {} if memo is None else memo
    patterns = memo.get(start_key)
    if patterns is None:
        with locked(cache, "patterns", start_key):
            if cache is not None:
                path = cache.get("patterns", start_key, suffix=".npz", log=log)
                patterns = None if path is None else _patterns_from_file(path)
            if patterns is None:
                controller = controller_for(start)
                for i, motion in enumerate(request.trajectories):
                    part = collect_patterns(controller, motion, params=request.params, fmu=fmu, dt=request.hold,
                                            hold=request.hold_rule, interface=request.interface,
                                            residual_of=residual_of, source=f"round 0, motion {i}")
                    patterns = part if patterns is None else patterns.concatenate(part)
                if cache is not None:
                    cache.put("patterns", start_key, _patterns_to_bytes(patterns), suffix=".npz",
                              record=request.inputs())
    memo[start_key] = patterns
    learned = teach(start, request.trajectories, refit=refit, controller_for=controller_for,
                    rounds=plan.get("rounds", 1), params=request.params, fmu=fmu, dt=request.hold,
                    hold=request.hold_rule, interface=request.interface, residual_of=residual_of,
                    first_patterns=patterns)
    network = learned.network
    if not gated:  # the envelope of the patterns, in this network's own inputs (for coverage reports)
        z = network.features(learned.patterns.q, learned.patterns.qd, learned.patterns.qdd)
        envelope = Envelope.of(z, network.inputs, t=learned.patterns.t, valid=learned.patterns.valid)
        network = network.with_joints(network.joints, rounds=plan.get("rounds", 1), envelope=envelope.to_dict())
    trained = TrainedNetwork(network, learned.summary(), key, seconds=time.perf_counter() - began)
    if cache is not None:
        cache.put_json("networks", key, entry_of(trained), record=request.inputs())
    return trained


def entry_of(trained: TrainedNetwork) -> dict:
    """A trained network as JSON (what the cache stores and sweep tasks pass on):
    ``{"network": ..., "summary": ...}``."""
    return {"network": trained.network.to_dict(), "summary": trained.summary}


def from_entry(entry: dict, key: str, *, where: str, cached: bool = False, seconds: float = 0.0) -> TrainedNetwork:
    """Inverse of :func:`entry_of` (the network's ``format`` says its kind); a malformed
    network, or an artifact of another kind, is refused naming ``where``."""
    from pycontrol.control.artifacts import artifact_from_dict
    from pycontrol.learning.identify import IdentifiedModel
    from pycontrol.learning.residual import GatedResidualNetwork

    network = artifact_from_dict(entry["network"], where=where,
                                 expect=(GaussianNetwork, GatedResidualNetwork, IdentifiedModel))
    return TrainedNetwork(network, entry["summary"], key, cached=cached, seconds=seconds)
