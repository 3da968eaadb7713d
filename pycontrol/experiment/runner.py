"""Run a scenario: objective trajectory, (trained) controllers, the plant, metrics, files.

One pipeline for every scenario file (and for Table 1, whose cases are scenario files)::

    path --time law--> objective trajectory --controller--> held u --plant FMU--> motion
    training path --fixed period--> training motion --training stage--> networks

Each controller of ``controllers.compare`` is built from the registry
(:mod:`pycontrol.experiment.registry`); a learned one asks the training stage
(:func:`pycontrol.experiment.stages.train`) for its network, which comes from the cache
when the same training ran before, or from a saved network file the scenario names
(``controllers.networks``). Every controller drives the plant from the same start, on the
trajectory, with the same hold rule (:func:`pycontrol.control.drive.drive`).

A controller that fails (a refused network file, a motion outside its network's range, a
plant error) does not stop the others: its entry carries the error.

Results are deterministic: the same scenario gives the same ``summary.json`` byte for
byte, whether its networks were trained or read from the cache (wall times and cache hits
go to ``timings.json``).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from pycontrol.control.drive import Run, drive, torque_limits
from pycontrol.errors import ContourError
from pycontrol.experiment import builders, registry
from pycontrol.control.metrics import TrackingMetrics, contour_errors, run_metrics
from pycontrol.plant.table import write_number_csv

#: A run counts as saturated when a torque reaches this fraction of its limit.
SATURATION_FRACTION = 1.0 - 1e-9

#: The pictures each ``plots`` choice of ``ScenarioResult.write`` draws (coverage.png only
#: for a run with a gated network).
PLOTS = {"none": (), "summary": ("contour.png", "error.png"),
         "all": ("contour.png", "error.png", "torque.png", "coverage.png")}


@dataclass
class ControllerResult:
    """One controller on the scenario's trajectory (``error`` set when it failed).

    Attributes
    ----------
    name : registry key.
    metrics : the run's metrics (None when it failed).
    run : the plant run (None when it failed).
    contour_err_sharp_max_mm : largest distance to the sharp polyline [mm] (polyline paths).
    coverage : a learned controller's training envelope's coverage of the objective
        trajectory (:class:`pycontrol.learning.envelope.Coverage`), or None.
    error : what went wrong, or None.
    """

    name: str
    metrics: TrackingMetrics | None = None
    run: Run | None = field(default=None, repr=False)
    contour_err_sharp_max_mm: float | None = None
    coverage: object = None
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None

    @property
    def saturated(self) -> bool:
        return self.ok and max(self.metrics.torque_use) >= SATURATION_FRACTION

    def table(self):
        """The run's signals (:func:`run_table`); ContourError if the controller failed."""
        if self.run is None:
            raise ContourError(f"{registry.label(self.name)} failed: {self.error}")
        return run_table(self.run)

    def as_array(self) -> np.ndarray:
        """The run's signals as a NumPy structured array (:func:`run_table`)."""
        return self.table().as_array()

    def summary(self) -> dict:
        out = {"label": registry.label(self.name)}
        if not self.ok:
            return {**out, "error": self.error}
        m = self.metrics
        out.update({"e_rms_cart_mm": m.e_rms_cart_mm, "e_rms_joint_rad": m.e_rms_joint_rad,
                    "contour_err_max_mm": m.contour_err_max_mm, "tau_ratio_max": max(m.torque_use),
                    "tau_ratio": list(m.torque_use), "saturated": self.saturated})
        if self.contour_err_sharp_max_mm is not None:
            out["contour_err_sharp_max_mm"] = self.contour_err_sharp_max_mm
        if self.coverage is not None:
            out["coverage"] = self.coverage.to_dict()
        return out


@dataclass
class ScenarioResult:
    """Everything a scenario run measured.

    Attributes
    ----------
    scenario : the validated scenario.
    trajectory : its objective trajectory.
    controllers : name -> :class:`ControllerResult`, in ``controllers.compare`` order.
    training : name -> per-round fit summaries of the learned controllers.
    networks : name -> the network each learned controller used.
    tau_max : the plant's torque limits [N.m].
    seconds : stage -> wall time [s]; ``cached`` lists the networks read from the cache.
    """

    scenario: object
    trajectory: object = field(repr=False)
    controllers: dict[str, ControllerResult]
    training: dict[str, list] = field(default_factory=dict)
    networks: dict = field(default_factory=dict, repr=False)
    tau_max: tuple[float, float] = (2.0, 1.0)
    seconds: dict = field(default_factory=dict)
    #: the plant's and the controllers' sources, as :meth:`Session.sources` gives them
    sources: dict = field(default_factory=dict)

    def e_rms_cart_mm(self, name: str) -> float:
        """Cartesian E_rms [mm] of controller ``name``; ContourError if it failed."""
        result = self.controllers[name]
        if not result.ok:
            raise ContourError(f"{self.scenario.name}: {registry.label(name)} failed: {result.error}")
        return result.metrics.e_rms_cart_mm

    def as_array(self) -> dict[str, np.ndarray]:
        """Controller name -> its run's signals as a NumPy structured array (the controllers
        that ran; :func:`run_table` names the fields)."""
        return {name: r.as_array() for name, r in self.controllers.items() if r.ok}

    def to_dataframe(self):
        """Every controller's signals in one :class:`pandas.DataFrame` with a ``controller``
        column (needs pandas; without it use :meth:`as_array`)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("to_dataframe() needs pandas (pip install pandas); as_array() gives the same columns "
                              "as NumPy structured arrays, one per controller") from None
        frames = [r.table().to_dataframe().assign(controller=name) for name, r in self.controllers.items() if r.ok]
        return pd.concat(frames, ignore_index=True)

    def write_csv(self, out_dir: str | Path) -> list[Path]:
        """One CSV per controller that ran, ``DIR/<controller>.csv`` (as :meth:`write`
        writes them); returns the files."""
        folder = Path(out_dir)
        folder.mkdir(parents=True, exist_ok=True)
        return [_write_csv(r.run, folder / f"{name}.csv") for name, r in self.controllers.items() if r.ok]

    def summary(self) -> dict:
        """The contents of ``summary.json`` (deterministic)."""
        sc = self.scenario
        return {
            "scenario": sc.name, "description": sc.description,
            "path": sc.path.kind, "law": sc.timing.law, "duration_s": self.trajectory.duration,
            "hold_s": sc.simulation.hold, "tau_max": list(self.tau_max),
            "controllers": {name: r.summary() for name, r in self.controllers.items()},
            "training": {name: [{k: v for k, v in fit.items() if k != "seconds"} for fit in rounds]
                         for name, rounds in self.training.items()},
            **self.sources,
        }

    def write(self, out_dir: str | Path, *, plots: str = "all") -> list[Path]:
        """Write ``summary.json``, ``timings.json``, one CSV per controller, the PNG
        pictures, the networks and ``index.html``, the page that shows them.

        Parameters
        ----------
        out_dir : str or Path
            The folder (made if missing).
        plots : str
            The pictures to draw (``PLOTS``): ``"all"`` (the default: what the page is
            for), ``"summary"`` (contour.png and error.png, the two the page leads
            with) or ``"none"`` (matplotlib is not even imported). A picture of an
            earlier run in the folder that this one does not draw is removed.

        Returns
        -------
        list of Path
            The files written.
        """
        from pycontrol.experiment import report_page

        if plots not in PLOTS:
            raise ContourError(f"plots = {plots!r}: expected one of {', '.join(PLOTS)}")
        folder = Path(out_dir)
        folder.mkdir(parents=True, exist_ok=True)
        written = [folder / "summary.json", folder / "timings.json"]
        written[0].write_text(json.dumps(self.summary(), indent=1, sort_keys=True) + "\n")
        fits = {f"fit {name} round {i}": fit.get("seconds") for name, rounds in self.training.items()
                if name not in self.seconds.get("cached", ()) for i, fit in enumerate(rounds)}
        written[1].write_text(json.dumps({**self.seconds, **fits}, indent=1, sort_keys=True) + "\n")
        ok = {name: r for name, r in self.controllers.items() if r.ok}
        for name, r in ok.items():
            written.append(_write_csv(r.run, folder / f"{name}.csv"))
        for name, net in self.networks.items():
            written.append(net.save(folder / "networks" / f"{name}.json"))
        pictures = self._write_pictures(folder, ok, PLOTS[plots]) if ok and PLOTS[plots] else []
        for stale in set(PLOTS["all"]) - {p.name for p in pictures}:
            (folder / stale).unlink(missing_ok=True)
        written += pictures
        written.append(report_page.write_run_page(self.summary(), folder, [p.name for p in pictures]))
        return written

    def _write_pictures(self, folder: Path, ok: dict, names: tuple[str, ...]) -> list[Path]:
        """The pictures ``names`` (of contour.png, error.png, torque.png and, with a gated
        network, coverage.png) of the controllers that ran, ``ok``: name -> result."""
        from pycontrol.experiment import report

        written = []
        shown_as = {n: registry.label(n) + (" (saturated)" if r.saturated else "") for n, r in ok.items()}
        runs = {shown_as[n]: r.run for n, r in ok.items()}
        first = next(iter(runs.values()))
        title = self.scenario.name
        path = self.trajectory.path
        errors = {k: contour_errors(path, r.result.xy) * 1e3 for k, r in runs.items()}
        if "contour.png" in names:
            written.append(report.save(report.contour_figure(
                first.desired.p, {k: r.result.xy for k, r in runs.items()}, title=title,
                contour_max_mm={k: float(np.max(e)) for k, e in errors.items()}), folder / "contour.png"))
        if "error.png" in names:
            written.append(report.save(report.error_figure(first.result.t, errors, title=f"{title}: contour error"),
                                       folder / "error.png"))
        if "torque.png" in names:
            planned = self.scenario.limits.tau_max if self.scenario.timing.law in ("paper", "optimal") else None
            written.append(report.save(report.torque_figure(
                first.result.t, {k: r.result.tau for k, r in runs.items()}, self.tau_max, planned=planned,
                title=f"{title}: motor torque"), folder / "torque.png"))
        gated = next((n for n in ok if n in self.networks and registry.kind(n).network.form == "gated"), None)
        if gated is not None and "coverage.png" in names:  # the default learned controller: where it holds
            net, desired = self.networks[gated], ok[gated].run.desired
            distance = net.envelope.sample_distance(net.features(desired.q, desired.qd, desired.qdd))
            shown = {shown_as[n]: errors[shown_as[n]] for n in ("nominal", gated) if n in ok}
            written.append(report.save(report.coverage_figure(
                desired.t, shown, distance, gate=net.evaluate(desired.q, desired.qd, desired.qdd)["gate"],
                margin=net.margin, title=f"{title}: {registry.label(gated)} and its training envelope"),
                folder / "coverage.png"))
        return written


def _columns(run: Run) -> dict[str, np.ndarray]:
    """Objective and actual signals of one run by CSV header (name[unit]), one row per
    hold instant, SI units."""
    d, r = run.desired, run.result
    return {"t[s]": r.t, "u1[rad]": r.u[:, 0], "u2[rad]": r.u[:, 1],
            "q1_d[rad]": d.q[:, 0], "q2_d[rad]": d.q[:, 1], "q1[rad]": r.q[:, 0], "q2[rad]": r.q[:, 1],
            "qd1[rad/s]": r.qd[:, 0], "qd2[rad/s]": r.qd[:, 1],
            "tau1[N.m]": r.tau[:, 0], "tau2[N.m]": r.tau[:, 1],
            "x_d[m]": d.p[:, 0], "y_d[m]": d.p[:, 1], "x[m]": r.x, "y[m]": r.y}


def run_table(run: Run):
    """One run's signals as a :class:`pycontrol.plant.table.ResultTable` (fields ``time``,
    ``u1``, ``u2``, ``q1_d``, ``q2_d``, ``q1``, ``q2``, ``qd1``, ``qd2``, ``tau1``,
    ``tau2``, ``x_d``, ``y_d``, ``x``, ``y``: the CSV's columns without their units)."""
    from pycontrol.plant.table import ResultTable

    cols = {("time" if k == "t[s]" else k.split("[")[0]): v for k, v in _columns(run).items()}
    return ResultTable.from_columns(cols)


def _write_csv(run: Run, path: Path) -> Path:
    """Objective and actual signals of one run, one row per hold instant, SI units."""
    return write_number_csv(path, _columns(run))


def _package_record(package) -> dict:
    """A package as a run records it: its folder only when it is not the shipped one (a
    summary stays the same from one checkout to another)."""
    record = package.record()
    if package.is_shipped:
        record.pop("folder")
    return record


class Session:
    """What the controllers of one scenario share: the plant, the model, the objective and
    training motions, the training stage (cache and in-run memo).

    Parameters
    ----------
    scenario : a validated :class:`pycontrol.experiment.scenario.Scenario`.
    base_dir : folder of the scenario file (resolves CSV paths and network files).
    fmu : the open plant :class:`pycontrol.plant.Fmu`.
    cache : a :class:`pycontrol.cache.Cache` for trained networks, or None.
    trained : networks trained elsewhere (a sweep's training tasks), by request key:
        :class:`~pycontrol.experiment.stages.TrainedNetwork` objects used before the cache,
        or a :class:`~pycontrol.errors.ContourError` for a training that failed there (the
        controller then fails with it instead of training here).
    log : callable taking progress lines, or None.

    Notes
    -----
    The objective trajectory is built when first used (:attr:`trajectory`), so asking for
    the training requests alone does not time the test path.
    """

    def __init__(self, scenario, *, base_dir: Path, fmu, cache=None, trained=None, log=None):
        self.scenario, self.base_dir, self.fmu, self.cache, self.log = scenario, Path(base_dir), fmu, cache, log
        self.trained = dict(trained or {})
        self.params = builders.plant_parameters(scenario)
        self.model = builders.controller_model(scenario, fmu.parameters)
        self.tau_max = torque_limits(fmu, self.params)
        self._training_motions = None
        self._memo: dict = {}

    def sources(self, *, fmu_given: bool) -> dict:
        """What the plant and the controllers' model come from, as ``summary.json`` records
        it: ``plant`` (the package, or the FMU given, its SHA-256 and the source it records;
        the parameter values the plant runs with), ``nominal`` (the package and the model's
        parameters) and ``notes`` (plant parameters the model does not have)."""
        from pycontrol.experiment.tables import nominal_package, plant_package, plant_parameters_unseen, unseen_note

        fmu = self.fmu
        origin = ({"fmu": str(fmu.path), "fmu_sha256": fmu.digest, "recorded_source": fmu.source} if fmu_given
                  else {**_package_record(plant_package(self.scenario)), "fmu_sha256": fmu.digest})
        plant_values = {**fmu.parameters, **self.params}
        unseen = plant_parameters_unseen(self.scenario)
        nominal = nominal_package(self.scenario)
        notes = [unseen_note(unseen, nominal)] if unseen else []
        return {"plant": {**origin, "parameters": {k: float(v) for k, v in sorted(plant_values.items())}},
                "nominal": {**_package_record(nominal), "parameters": dict(sorted(self.model.parameters.items()))},
                "notes": notes}

    @cached_property
    def trajectory(self):
        """The scenario's objective trajectory (built on first use)."""
        return builders.objective_trajectory(self.scenario, base_dir=self.base_dir, model=self.model)

    def training_request(self, recipe):
        """The :class:`~pycontrol.experiment.stages.TrainingRequest` of a network recipe."""
        from pycontrol.experiment.stages import TrainingRequest

        sc, tr = self.scenario, self.scenario.training
        if self._training_motions is None:
            self._training_motions = builders.training_motions(sc, base_dir=self.base_dir, model=self.model)
        plan = {"method": tr.method, "rounds": tr.rounds, "z_max_ratio": tr.z_max_ratio, "seed": tr.seed}
        if recipe.form in ("gated", "identified"):  # the paper's fit options do not apply, nor theirs to it
            plan = {"rounds": tr.rounds, "units": tr.units}
        logs, motions = (), tuple(r for _, r in self._training_motions)
        if tr.logs:
            from pycontrol.cache import file_digest

            logs = tuple(str(self.base_dir / name) for name in tr.logs)
            motions = tuple({"log": Path(name).name, "sha256": file_digest(path)} for name, path in zip(tr.logs, logs))
            plan = {**plan, "log_columns": dict(sorted(tr.log_columns.items())),
                    "log_units": dict(sorted(tr.log_units.items())), "identification": tr.identification}
        return TrainingRequest(recipe=recipe, model=self.model,
                               trajectories=tuple(t for t, _ in self._training_motions), logs=logs,
                               motions=motions, plan=plan,
                               params=self.params, fmu_digest=self.fmu.digest, hold=sc.simulation.hold,
                               hold_rule=sc.simulation.hold_rule, interface=sc.simulation.interface)

    def training_requests(self) -> dict:
        """Controller name -> :class:`~pycontrol.experiment.stages.TrainingRequest` of every
        controller of the scenario that trains a network (not those given a saved file)."""
        out = {}
        for name in self.scenario.controllers.compare:
            kind = registry.kind(name)
            if kind.learned and kind.network.trained and name not in self.scenario.controllers.networks:
                out[name] = self.training_request(kind.network)
        return out

    def network(self, name: str):
        """The network of learned controller ``name``: the scenario's saved file, or the
        training stage's. Returns ``(network, fit summaries, cached)``."""
        from pycontrol.experiment.stages import train

        kind = registry.kind(name)
        saved = self.scenario.controllers.networks.get(name)
        if saved is not None:
            network = load_saved(self.base_dir / saved, kind)
            check_saved_network(network, kind, self.model, where=f"controllers.networks.{name} = {saved!r}")
            return network, [], True
        request = self.training_request(kind.network)
        given = self.trained.get(request.key()) if kind.network.trained else None
        if isinstance(given, ContourError):
            raise given
        if given is not None:
            return given.network, given.summary, True
        trained = train(request, fmu=self.fmu, cache=self.cache, memo=self._memo, log=self.log, label=kind.label)
        return trained.network, trained.summary, trained.cached

    def ilc_key(self) -> str:
        """The cache key of the ILC stage (:meth:`ilc`): a hash of the trials, the test
        motion, the nominal model, the plant, the simulation settings and the code."""
        from pycontrol.cache import digest
        from pycontrol.control.ilc import DEFAULT_WEIGHT
        from pycontrol.experiment.stages import training_code_version

        sc, sim = self.scenario, self.scenario.simulation
        timing = {"law": sc.timing.law, "period": sc.timing.period, "limits": sc.limits.model_dump()}
        return digest({"ilc": {"trials": sc.controllers.ilc_trials, "weight": DEFAULT_WEIGHT},
                       "motion": builders.motion_record(sc.path, base_dir=self.base_dir, law=timing),
                       "nominal": {"parameters": self.model.parameters, "sign_smoothing": self.model.sign_smoothing},
                       "plant": self.params, "fmu_sha256": self.fmu.digest,
                       "simulation": {"hold": sim.hold, "hold_rule": sim.hold_rule, "interface": sim.interface},
                       "code": training_code_version()})

    def ilc(self):
        """The command table after ``controllers.ilc_trials`` ILC trials on the test motion
        (:mod:`pycontrol.control.ilc`), from the cache when the same trials ran before.
        Returns ``(controller, summary, cached)``."""
        from pycontrol.cache import locked
        from pycontrol.control.artifacts import artifact_from_dict
        from pycontrol.control.ilc import HeldCommandTable, iterate

        sc, sim = self.scenario, self.scenario.simulation
        key = self.ilc_key()
        with locked(self.cache, "ilc", key):
            if self.cache is not None:
                entry = self.cache.get_json("ilc", key, log=self.log)
                if entry is not None:
                    table = artifact_from_dict(entry["table"], where=f"cache entry ilc/{key[:16]}",
                                               expect=HeldCommandTable)
                    return table, [entry["summary"]], True
            if self.log:
                self.log(f"ILC: {sc.controllers.ilc_trials} trials on the test motion")
            result = iterate(self.trajectory, model=self.model, trials=sc.controllers.ilc_trials, params=self.params,
                             fmu=self.fmu, dt=sim.hold, hold=sim.hold_rule, interface=sim.interface)
            table = result.controller
            if self.cache is not None:
                self.cache.put_json("ilc", key, {"table": table.to_dict(), "summary": result.summary()})
            return table, [result.summary()], False

    def run(self, name: str, network=None) -> ControllerResult:
        """Drive controller ``name`` (with ``network`` when learned) along the trajectory."""
        sim = self.scenario.simulation
        controller = registry.kind(name).build(self.model, network)
        run = drive(controller, self.trajectory, params=self.params, fmu=self.fmu, dt=sim.hold,
                    hold=sim.hold_rule, interface=sim.interface)
        metrics = run_metrics(run, tau_max=self.tau_max, path=self.trajectory.path)
        sharp = builders.sharp_polyline(self.scenario.path, base_dir=self.base_dir)
        sharp_err = None if sharp is None else float(contour_errors(sharp, run.result.xy).max() * 1e3)
        return ControllerResult(name, metrics, run, sharp_err,
                                coverage=None if network is None else network.coverage(run.desired))


def load_saved(path: Path, kind):
    """A saved artifact file, refused unless it is the kind controller ``kind`` uses."""
    from pycontrol.control.artifacts import load_artifact

    return load_artifact(path, expect=kind.network.artifact)


def check_saved_network(network, kind, model, *, where: str) -> None:
    """Refuse a saved network whose inputs or recorded nominal model differ from what
    controller ``kind`` and the scenario's ``model`` need (:class:`ContourError`)."""
    recipe = kind.network
    if recipe.form == "paper" and network.friction != recipe.friction:
        expected = "FC (5 inputs, with f)" if recipe.friction else "NFC (4 inputs, without f)"
        raise ContourError(f"{where}: the network's inputs are {list(network.inputs)}; {kind.label} needs {expected}")
    recorded = network.metadata.get("request", {}).get("recipe", {})
    if recorded and bool(recorded.get("residual")) != recipe.residual:
        raise ContourError(f"{where}: the network was trained as {'a residual' if recorded.get('residual') else 'an'}"
                           f" inverse model; {kind.label} needs {'a residual' if recipe.residual else 'an'} one")
    expected_smoothing = 0.0 if recipe.form == "paper" and recipe.exact_sign else model.sign_smoothing
    if recipe.form == "paper":
        start = network.nominal_parameters
    else:  # identified parameters: the model it started from is the one to match
        start = network.metadata.get("request", {}).get("nominal", {}).get("parameters", {})
    differ = sorted(k for k in model.parameters if start.get(k) != model.parameters[k])
    if differ or network.sign_smoothing != expected_smoothing:
        shown = ", ".join(f"{k} = {start.get(k)!r} (scenario: {model.parameters[k]!r})" for k in differ[:6])
        if network.sign_smoothing != expected_smoothing:
            shown += (", " if shown else "") + (f"sign_smoothing = {network.sign_smoothing!r} "
                                                 f"(scenario: {expected_smoothing!r})")
        raise ContourError(f"{where}: the network was trained for another nominal model: {shown}")


def run_scenario(scenario, *, base_dir: str | Path = ".", fmu=None, cache=None, trained=None,
                 log=None, plant_cache="current") -> ScenarioResult:
    """Run every controller of ``scenario`` on its objective trajectory.

    Parameters
    ----------
    scenario : a validated :class:`pycontrol.experiment.scenario.Scenario`.
    base_dir : folder of the scenario file (resolves CSV paths and network files).
    fmu : an open :class:`pycontrol.plant.Fmu` or a path (an FMU from elsewhere), or None
        (the FMU of ``plant.modelica``'s package, from ``plant_cache``).
    cache : a :class:`pycontrol.cache.Cache` for the trained networks, or None (train, keep
        nothing).
    trained : networks trained elsewhere, by request key (see :class:`Session`).
    log : optional callable taking progress messages.
    plant_cache : where the plant package's FMU is built (a
        :class:`pycontrol.cache.Cache`; None: a temporary folder; ``"current"``: the
        caller's, :func:`pycontrol.cache.current`).
    """
    from pycontrol import plant

    owner = fmu if isinstance(fmu, plant.Fmu) else plant.Fmu(builders.plant_fmu(scenario, fmu=fmu, cache=plant_cache, log=log))
    seconds: dict = {"cached": []}
    try:
        began = time.perf_counter()
        session = Session(scenario, base_dir=Path(base_dir), fmu=owner, cache=cache, trained=trained, log=log)
        trajectory = session.trajectory  # a path no law can time fails the whole run, here
        seconds["trajectory"] = time.perf_counter() - began
        results, training, networks = {}, {}, {}
        for name in scenario.controllers.compare:
            kind = registry.kind(name)
            network = None
            try:
                if kind.learned or kind.repeats:
                    began = time.perf_counter()
                    network, training[name], cached = session.network(name) if kind.learned else session.ilc()
                    if kind.learned:
                        networks[name] = network
                    seconds[f"network {name}"] = time.perf_counter() - began
                    if cached:
                        seconds["cached"].append(name)
                if log:
                    log(f"running {kind.label}")
                began = time.perf_counter()
                results[name] = session.run(name, network)
                seconds[f"run {name}"] = time.perf_counter() - began
            except ContourError as exc:
                results[name] = ControllerResult(name, error=str(exc))
                if log:
                    log(f"{kind.label} failed: {exc}")
    finally:
        if owner is not fmu:
            owner.close()
    sources = session.sources(fmu_given=fmu is not None)
    note = saturation_note(scenario, results)
    if note:
        sources["notes"] = [*sources["notes"], note]
    return ScenarioResult(scenario=scenario, trajectory=trajectory, controllers=results, training=training,
                          networks=networks, tau_max=tuple(float(v) for v in session.tau_max), seconds=seconds,
                          sources=sources)


def saturation_note(scenario, results: dict) -> str | None:
    """The note of a run in which every controller that ran reached the torque limit on a
    planned time law (paper, optimal): the plan used the limit the nominal model allows, and
    this plant needs more; what to set (``limits.torque_margin``). None otherwise."""
    ran = [r for r in results.values() if r.ok]
    law = scenario.timing.law
    if not ran or law not in ("paper", "optimal") or not all(r.saturated for r in ran):
        return None
    margin = scenario.limits.torque_margin
    return (f"every controller reached the torque limit: the {law} law plans to {1 - margin:.0%} of limits.tau_max "
            "with the nominal model, and this plant needs more (more friction or inertia than the model has); set "
            f"limits.torque_margin (now {margin:g}; e.g. {min(margin + 0.1, 0.5):g}) to leave room for it")
