"""Run a scenario: objective trajectory, (trained) controllers, the plant, metrics, files.

One pipeline for every scenario file (and for Table 1, whose cases are scenario files)::

    path --time law--> objective trajectory --controller--> held u --plant FMU--> motion
    training path --fixed period--> training trajectory --learn--> GNN-NFC, GNN-FC

Every controller drives the plant from the same start: on the trajectory,
``q(0) = q_d(0)``, ``qd(0) = qd_d(0)`` (:func:`pycontrol.controllers.drive`), with the same
hold rule. Results are deterministic: the same scenario gives the same ``summary.json``
byte for byte (wall times are kept out of it, in ``timings.json``).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pycontrol import controllers as ctl
from pycontrol.builders import build_path, nominal_model
from pycontrol.metrics import TrackingMetrics, contour_errors, run_metrics

#: Scenario controller ids -> report labels.
LABELS = {
    "taught": "taught data", "mtd": "MTD", "nominal": "nominal inverse",
    "gnn_untrained": "GNN untrained", "gnn_nfc": "GNN-NFC", "gnn_fc": "GNN-FC",
    "gnn_residual": "nominal + GNN residual", "gnn_fc_exact_sgn": "GNN-FC, exact sgn in the friction input",
    "gnn_fc_cholesky": "GNN-FC, all parameters at once (Cholesky)",
}
#: A run counts as saturated when a torque reaches this fraction of its limit.
SATURATION_FRACTION = 1.0 - 1e-9


@dataclass
class ControllerResult:
    """One controller on the scenario's trajectory."""

    name: str
    metrics: TrackingMetrics
    run: ctl.Run = field(repr=False)
    contour_err_sharp_max_mm: float | None = None

    @property
    def saturated(self) -> bool:
        return max(self.metrics.torque_use) >= SATURATION_FRACTION

    def summary(self) -> dict:
        m = self.metrics
        out = {"label": LABELS[self.name], "e_rms_cart_mm": m.e_rms_cart_mm,
               "e_rms_joint_rad": m.e_rms_joint_rad, "contour_err_max_mm": m.contour_err_max_mm,
               "tau_ratio_max": max(m.torque_use), "tau_ratio": list(m.torque_use),
               "saturated": self.saturated}
        if self.contour_err_sharp_max_mm is not None:
            out["contour_err_sharp_max_mm"] = self.contour_err_sharp_max_mm
        return out


@dataclass
class ScenarioResult:
    """Everything a scenario run measured."""

    scenario: object
    trajectory: object = field(repr=False)
    controllers: dict[str, ControllerResult]
    training: dict[str, list] = field(default_factory=dict)
    networks: dict = field(default_factory=dict, repr=False)
    tau_max: tuple[float, float] = (2.0, 1.0)
    seconds: dict[str, float] = field(default_factory=dict)

    def summary(self) -> dict:
        """The contents of ``summary.json`` (deterministic)."""
        sc = self.scenario
        traj = self.trajectory
        return {
            "scenario": sc.name, "description": sc.description,
            "path": sc.path.kind, "law": sc.timing.law, "duration_s": traj.duration,
            "hold_s": sc.simulation.hold, "tau_max": list(self.tau_max),
            "controllers": {name: r.summary() for name, r in self.controllers.items()},
            "training": {name: [{k: v for k, v in fit.items() if k != "seconds"} for fit in rounds]
                         for name, rounds in self.training.items()},
        }

    def write(self, out_dir: str | Path) -> list[Path]:
        """``summary.json``, ``timings.json``, one CSV per controller, PNG plots, the
        trained networks; returns the files written."""
        from pycontrol import report

        folder = Path(out_dir)
        folder.mkdir(parents=True, exist_ok=True)
        written = [folder / "summary.json", folder / "timings.json"]
        written[0].write_text(json.dumps(self.summary(), indent=1, sort_keys=True) + "\n")
        fits = {f"fit {name} round {i}": fit.get("seconds") for name, rounds in self.training.items()
                for i, fit in enumerate(rounds)}
        written[1].write_text(json.dumps({**self.seconds, **fits}, indent=1, sort_keys=True) + "\n")
        for name, r in self.controllers.items():
            written.append(_write_csv(r.run, folder / f"{name}.csv"))
        for name, net in self.networks.items():
            written.append(net.save(folder / "networks" / f"{name}.json"))
        runs = {LABELS[n]: r.run for n, r in self.controllers.items()}
        first = next(iter(runs.values()))
        title = self.scenario.name
        objective = first.desired.p
        written.append(report.save(report.contour_figure(
            objective, {k: r.result.xy for k, r in runs.items()}, title=title), folder / "contour.png"))
        path = self.trajectory.path
        errors = {k: contour_errors(path, r.result.xy) * 1e3 for k, r in runs.items()}
        written.append(report.save(report.error_figure(first.result.t, errors, title=f"{title}: contour error"),
                                   folder / "error.png"))
        written.append(report.save(report.torque_figure(first.result.t, {k: r.result.tau for k, r in runs.items()},
                                                        self.tau_max, title=f"{title}: motor torque"),
                                   folder / "torque.png"))
        return written


def _write_csv(run: ctl.Run, path: Path) -> Path:
    """Objective and actual signals of one run, one row per hold instant, SI units."""
    d, r = run.desired, run.result
    cols = {"t[s]": r.t, "u1[rad]": r.u[:, 0], "u2[rad]": r.u[:, 1],
            "q1_d[rad]": d.q[:, 0], "q2_d[rad]": d.q[:, 1], "q1[rad]": r.q[:, 0], "q2[rad]": r.q[:, 1],
            "qd1[rad/s]": r.qd[:, 0], "qd2[rad/s]": r.qd[:, 1],
            "tau1[N.m]": r.tau[:, 0], "tau2[N.m]": r.tau[:, 1],
            "x_d[m]": d.p[:, 0], "y_d[m]": d.p[:, 1], "x[m]": r.x, "y[m]": r.y}
    np.savetxt(path, np.column_stack(list(cols.values())), delimiter=",", header=",".join(cols),
               comments="", fmt="%.17g")
    return path


def plant_parameters(scenario) -> dict[str, float]:
    """FMU parameters of the actual plant: ``[plant]``, with ``limits.tau_max`` as the
    saturation unless ``[plant]`` sets it."""
    tau = scenario.limits.tau_max
    return {"tau_max1": tau[0], "tau_max2": tau[1], **scenario.plant}


def model_for(scenario, fmu):
    """The controller's nominal model, its Coulomb sgn as the scenario says."""
    smoothing = scenario.nominal.sign_smoothing
    if smoothing == "plant":
        smoothing = float(scenario.plant.get("v_fric", fmu.parameters["v_fric"]))
    from dataclasses import replace

    return replace(nominal_model(scenario), sign_smoothing=float(smoothing))


def objective_trajectory(scenario, *, base_dir: Path, model):
    """The scenario's objective trajectory (path + time law)."""
    from pycontrol import paths, trajectory
    from pycontrol.kinematics import ArmKinematics
    from pycontrol.phase_plane import Limits

    kin = ArmKinematics.of(model)
    spec, lim = scenario.path, scenario.limits
    law = scenario.timing.law
    if law == "fixed_period":
        return trajectory.fixed_period(build_path(spec, base_dir=base_dir), period=scenario.timing.period,
                                       kinematics=kin)
    if law == "raw":
        if spec.kind in ("polyline", "csv"):
            from pycontrol.builders import read_points_csv

            points = spec.points if spec.kind == "polyline" else read_points_csv(base_dir / spec.file)
            path = paths.Polyline(points)
        else:
            path = build_path(spec, base_dir=base_dir)
        return trajectory.constant_speed(path, speed=lim.v_s, kinematics=kin)
    path = build_path(spec, base_dir=base_dir, a_c_max=lim.a_c_max)
    limits = Limits(tau_max=tuple(lim.tau_max), speed=lim.v_s, acceleration=lim.acceleration,
                    torque_rate=lim.torque_rate,
                    command_period=scenario.simulation.hold if lim.hold_aware else None)
    if law == "paper":
        return trajectory.paper(path, limits, a_c_max=lim.a_c_max, model=model, kinematics=kin)
    return trajectory.optimal(path, limits, model=model, kinematics=kin)


def _sharp_polyline(scenario, base_dir: Path):
    """The sharp objective contour of a polyline scenario (None for curves)."""
    from pycontrol import paths
    from pycontrol.builders import read_points_csv

    spec = scenario.path
    if spec.kind == "polyline":
        return paths.Polyline(spec.points)
    if spec.kind == "csv":
        return paths.Polyline(read_points_csv(base_dir / spec.file))
    return None


def training_trajectory(scenario, *, base_dir: Path):
    """The scenario's training trajectory: ``[training].path`` at its fixed period."""
    from pycontrol import trajectory

    tr = scenario.training
    return trajectory.fixed_period(build_path(tr.path, base_dir=base_dir), period=tr.period)


def untrained_network(scenario, *, model, train, params, friction: bool = True):
    """The appendix's network for ``scenario``: Z_max = ``training.z_max_ratio`` x the
    range of ``train`` (sampled at the hold period), metadata naming where it came from."""
    from pycontrol.gnn import choose_z_max, features, initial_network

    tr = scenario.training
    sample = train.sample(scenario.simulation.hold)
    z = features(model, sample.q, sample.qd, sample.qdd, friction=friction)
    metadata = {"scenario": scenario.name, "plant_parameters": params,
                "nominal_parameters": model.parameters, "sign_smoothing": model.sign_smoothing,
                "training": tr.model_dump(), "seed": tr.seed}
    return initial_network(model, choose_z_max(z, ratio=tr.z_max_ratio), friction=friction, metadata=metadata)


def train_networks(scenario, names, *, base_dir: Path, model, params, fmu, log=None) -> tuple[dict, dict]:
    """Train the networks the ``gnn_*`` controllers in ``names`` need.

    Returns (name -> controller, name -> per-round training summaries), plus the trained
    networks through the controllers' ``network`` attributes.
    """
    from dataclasses import replace

    from pycontrol.gnn import initial_network
    from pycontrol.training import learn

    tr = scenario.training
    hold, rule = scenario.simulation.hold, scenario.simulation.hold_rule
    train = training_trajectory(scenario, base_dir=base_dir)

    def initial(*, friction: bool = True):
        return untrained_network(scenario, model=model, train=train, params=params, friction=friction)

    def fit(start, *, residual=False, parameterization=None, min_speed=0.0):
        if tr.method == "backprop":  # the paper's per-pattern descent fits every parameter
            parameterization = None
        result = learn(start, train, params=params, rounds=tr.rounds, fmu=fmu, dt=hold, hold=rule,
                       residual=residual, method=tr.method, parameterization=parameterization, seed=tr.seed,
                       min_speed=min_speed)
        return result.network, result.summary()

    out, summaries = {}, {}
    untrained = initial()
    metadata = untrained.metadata
    for name in names:
        if log:
            log(f"training {LABELS[name]}")
        if name == "gnn_untrained":
            out[name] = ctl.GnnController(untrained, label=LABELS[name])
            continue
        if name == "gnn_fc":
            net, summaries[name] = fit(untrained)
        elif name == "gnn_nfc":
            net, summaries[name] = fit(initial(friction=False))
        elif name == "gnn_fc_cholesky":
            net, summaries[name] = fit(untrained, parameterization="cholesky")
        elif name == "gnn_fc_exact_sgn":
            # the plant's Coulomb friction is smooth, the exact sgn is not: drop the patterns
            # near zero speed, where the two disagree (see pycontrol.training.fit)
            net, summaries[name] = fit(initial_network(replace(model, sign_smoothing=0.0), untrained.z_max,
                                                       metadata=metadata),
                                       min_speed=5 * model.sign_smoothing)
        elif name == "gnn_residual":
            start = initial_network(model, untrained.z_max, coefficients=np.zeros_like(untrained.z_max),
                                    metadata=metadata)
            net, summaries[name] = fit(start, residual=True)
            out[name] = ctl.ResidualGnn(net, label=LABELS[name])
            continue
        else:
            raise ValueError(f"not a network controller: {name}")
        out[name] = ctl.GnnController(net, label=LABELS[name])
    return out, summaries


def run_scenario(scenario, *, base_dir: str | Path = ".", fmu=None, log=None) -> ScenarioResult:
    """Run every controller of ``scenario`` on its objective trajectory.

    Parameters
    ----------
    scenario : a validated :class:`pycontrol.scenario.Scenario`.
    base_dir : folder of the scenario file (resolves CSV paths).
    fmu : an open :class:`pycontrol.plant.Fmu` (default: the project's FMU).
    log : optional callable taking progress messages.
    """
    from pycontrol import plant

    base_dir = Path(base_dir)
    owner = fmu if isinstance(fmu, plant.Fmu) else plant.Fmu(fmu)
    seconds = {}
    try:
        start = time.perf_counter()
        params = plant_parameters(scenario)
        model = model_for(scenario, owner)
        traj = objective_trajectory(scenario, base_dir=base_dir, model=model)
        seconds["trajectory"] = time.perf_counter() - start
        names = scenario.controllers.compare
        plan = {"taught": ctl.TaughtData(), "mtd": ctl.ModifiedTaughtData(model),
                "nominal": ctl.NominalInverse(model)}
        training = {}
        networks = [n for n in names if n.startswith("gnn")]
        if networks:
            start = time.perf_counter()
            learned, training = train_networks(scenario, networks, base_dir=base_dir, model=model,
                                               params=params, fmu=owner, log=log)
            plan.update(learned)
            seconds["training"] = time.perf_counter() - start
        tau_max = ctl.torque_limits(owner, params)
        sharp = _sharp_polyline(scenario, base_dir)
        results = {}
        for name in names:
            if log:
                log(f"running {LABELS[name]}")
            start = time.perf_counter()
            run = ctl.drive(plan[name], traj, params=params, fmu=owner, dt=scenario.simulation.hold,
                            hold=scenario.simulation.hold_rule, interface=scenario.simulation.interface)
            metrics = run_metrics(run, tau_max=tau_max, path=traj.path)
            sharp_err = None if sharp is None else float(contour_errors(sharp, run.result.xy).max() * 1e3)
            results[name] = ControllerResult(name, metrics, run, sharp_err)
            seconds[f"run {name}"] = time.perf_counter() - start
    finally:
        if owner is not fmu:
            owner.close()
    nets = {n: c.network for n, c in plan.items() if n in names and hasattr(c, "network")}
    return ScenarioResult(scenario=scenario, trajectory=traj, controllers=results, training=training,
                          networks=nets, tau_max=tuple(float(v) for v in tau_max), seconds=seconds)
