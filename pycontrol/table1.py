"""The paper's Table 1, Fig. 9's friction variants, and a plant the nominal model gets wrong.

Every case runs the same pipeline (:func:`run_case`):

1. the actual plant is the FMU with the case's parameters (Table 1 and Fig. 9: the
   nominal model with that case's friction); the nominal model
   (:class:`pycontrol.dynamics.NominalModel`) has the paper's parameters with the case's
   nominal friction, its Coulomb ``sgn`` regularized like the plant's (``tanh(qd/v_fric)``),
   since in Table 1 the plant *is* the model. (With the paper's exact ``sgn`` in the
   friction input, case 2 reaches only 9.2e-4 mm even with the low-speed patterns dropped;
   it is run as a variant.)
2. The training trajectory is the training curve (eq. 19 with harmonic
   :data:`TRAINING_HARMONIC`, ratio 1/5) and the test trajectory the 2 cm circle (eq. 20),
   both centred at :data:`CENTRE` and run at the fixed period of the case (10 s; 1 s in
   case 3). The centre is our choice (the paper gives none): at 0.305 m from the base the
   circle's largest joint speed is 0.0720 rad/s (joint 2) at a 10 s period, the paper's
   V_max.
3. The GNN-FC (5 inputs, 10 units) and GNN-NFC (4 inputs, 8 units) networks are
   initialized by the appendix with ``Z_max = 20 x`` the training trajectory's range and
   trained on the plant (:func:`pycontrol.training.learn`: teaching patterns from the
   untrained network's run, batch Levenberg-Marquardt; one round, since more rounds
   measured no better).
4. Every controller drives the plant along the circle from the same start, on the
   trajectory: ``q(0) = q_d(0)``, ``qd(0) = qd_d(0)`` through the FMU parameters
   ``q1_0 q2_0 qd1_0 qd2_0``, with the same hold rule (:mod:`pycontrol.controllers`:
   the command for the middle of each 1 ms hold); :mod:`pycontrol.metrics` scores it.

Torque limits: the FMU's defaults (2.0, 1.0 N.m) hold in cases 1 and 3; with the big
friction of case 2 the circle alone needs 0.90 N.m of joint 2's 1.0 N.m and any training
curve that covers it more (Fig. 9's mu = 0.8 needs 1.4 N.m on the circle), so those cases
raise both limits to :data:`BIG_FRICTION_TAU_MAX` (the paper's simulation shows no
saturation and gives no limits); max |tau|/tau_max is reported for every run.

Variants beyond the paper (reported beside the paper's form, see :func:`_variants`): a
residual network on top of the nominal inverse dynamics, the exact ``sgn`` friction
input, and a staged fit (each unit's own element first).

:func:`run_all` runs Table 1, Fig. 9 and the mismatch case; :meth:`Table1Report.write`
puts the JSON, a text report, PNG plots and the trained networks into one folder;
``pycontrol table1 --json PATH`` does both.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from pycontrol import controllers as ctl
from pycontrol.dynamics import PAPER_PARAMETERS, NominalModel
from pycontrol.errors import ContourError
from pycontrol.gnn import DEFAULT_Z_MAX_RATIO, choose_z_max, features, initial_network
from pycontrol.metrics import TrackingMetrics, contour_errors, run_metrics
from pycontrol.training import DEFAULT_RIDGE, learn

#: Circle and training-curve centre [m] (see the module docstring).
CENTRE = (0.28, 0.12)
#: Radius of the test circle and of the training curve's base circle [m] (the paper's 2 cm).
RADIUS = 0.02
#: Harmonic of the training curve (eq. 19 is garbled): 2, not 3, because at the 1 s period
#: of case 3 the harmonic-3 curve needs 1.14 x joint 1's torque limit, the harmonic-2
#: curve 0.64 x; it still covers the circle's range of every network input.
TRAINING_HARMONIC = 2
#: Torque limits [N.m] of both joints in the big-friction cases (see the module docstring).
BIG_FRICTION_TAU_MAX = 3.0
#: The paper's Table 1 (V_max [rad/s], E_fc and E_nfc [mm], their ratio).
PAPER_TABLE1 = {
    "case1": {"v_max": 0.072, "e_fc_mm": 0.0211, "e_nfc_mm": 0.0213, "ratio": 1.010},
    "case2": {"v_max": 0.072, "e_fc_mm": 0.0401, "e_nfc_mm": 0.5540, "ratio": 13.82},
    "case3": {"v_max": 0.720, "e_fc_mm": 0.0473, "e_nfc_mm": 0.1154, "ratio": 2.440},
}
#: Our goal per case: E_fc at most this fraction of the paper's, ratio at least the paper's.
GOAL_FRACTION = 0.1

FC, NFC, UNTRAINED = "GNN-FC", "GNN-NFC", "GNN untrained"


class Table1Error(ContourError):
    """A case cannot be run as asked."""


def _friction(d: float, mu: float) -> dict[str, float]:
    return {"D1": d, "D2": d, "mu1": mu, "mu2": mu}


@dataclass(frozen=True)
class Case:
    """One experiment: an actual plant, a nominal model, a speed.

    Attributes
    ----------
    key, label : identifiers for files and reports.
    friction : the nominal model's friction (FMU names D1 D2 mu1 mu2).
    period : period of the training curve and of the circle [s].
    plant : FMU parameters of the actual plant beyond ``friction`` (which the plant also
        takes unless ``plant`` overrides it): torque limits, mismatched masses, ...
    paper : the paper's numbers for this case, if any.
    """

    key: str
    label: str
    friction: dict[str, float]
    period: float = 10.0
    plant: dict[str, float] = field(default_factory=dict)
    paper: dict | None = None

    @property
    def plant_parameters(self) -> dict[str, float]:
        """FMU parameters of the actual plant."""
        return {**self.friction, **self.plant}


TABLE1_CASES = (
    Case("case1", "Case 1: small friction", _friction(0.008, 0.0008), 10.0, paper=PAPER_TABLE1["case1"]),
    Case("case2", "Case 2: big friction", _friction(8.0, 0.32), 10.0,
         plant={"tau_max1": BIG_FRICTION_TAU_MAX, "tau_max2": BIG_FRICTION_TAU_MAX},
         paper=PAPER_TABLE1["case2"]),
    Case("case3", "Case 3: small friction, 10x speed", _friction(0.008, 0.0008), 1.0,
         paper=PAPER_TABLE1["case3"]),
)

_BIG = {"tau_max1": BIG_FRICTION_TAU_MAX, "tau_max2": BIG_FRICTION_TAU_MAX}
FIG9_CASES = (
    Case("fig9_mixed", "Fig. 9(a): mixed friction (D = 8.0, mu = 0.8)", _friction(8.0, 0.8), plant=_BIG),
    Case("fig9_coulomb", "Fig. 9(b): Coulomb friction only (mu = 0.8)", _friction(0.0, 0.8), plant=_BIG),
    Case("fig9_viscous", "Fig. 9(c): viscous friction only (D = 8.0)", _friction(8.0, 0.0), plant=_BIG),
)


def mismatch_case(*, period: float = 10.0) -> Case:
    """An actual plant the nominal model gets wrong (beyond the paper's simulation).

    Nominal model: the paper's parameters with case 2's big friction. Actual plant: link 2
    20 % heavier, both torque constants 10 % lower, friction 1.5 x, and a Stribeck excess the
    nominal model lacks (static friction 1.5 x the Coulomb level, decaying over 0.02 rad/s).
    """
    nominal = _friction(8.0, 0.32)
    p = PAPER_PARAMETERS
    plant = {"m2": 1.2 * p["m2"], "Kt1": 0.9 * p["Kt1"], "Kt2": 0.9 * p["Kt2"],
             "D1": 1.5 * 8.0, "D2": 1.5 * 8.0, "mu1": 1.5 * 0.32, "mu2": 1.5 * 0.32,
             "mu_s1": 0.5 * 1.5 * 0.32, "mu_s2": 0.5 * 1.5 * 0.32, "v_st": 0.02, **_BIG}
    return Case("mismatch", "Actual plant differs from the nominal model", nominal, period, plant=plant)


@dataclass(frozen=True)
class Setup:
    """Options shared by every case.

    Attributes
    ----------
    centre, radius, harmonic : the circle and the training curve (see the module docstring).
    z_max_ratio : Z_max / the training trajectory's range (:func:`pycontrol.gnn.choose_z_max`).
    rounds : collect/refit rounds of the training.
    parameterization, ridge : the fit (:func:`pycontrol.training.fit`).
    dt, hold : hold period [s] and rule (:mod:`pycontrol.controllers`).
    variants : also run the variants beyond the paper (reported beside its form).
    """

    centre: tuple[float, float] = CENTRE
    radius: float = RADIUS
    harmonic: int = TRAINING_HARMONIC
    z_max_ratio: float = DEFAULT_Z_MAX_RATIO
    rounds: int = 1
    parameterization: str = "cholesky"
    ridge: float = DEFAULT_RIDGE
    dt: float = ctl.DEFAULT_DT
    hold: str = ctl.DEFAULT_HOLD
    variants: bool = True


@dataclass
class ControllerOutcome:
    """One controller on the test circle: its metrics and the run (not serialized)."""

    label: str
    metrics: TrackingMetrics
    run: ctl.Run = field(repr=False)


@dataclass
class CaseResult:
    """Everything one case measured.

    Attributes
    ----------
    case : the case.
    outcomes : controller label -> outcome, the paper's controllers first, then variants.
    training : label -> list of per-round fit summaries.
    networks : label -> trained network.
    seconds : wall time of the case [s].
    """

    case: Case
    outcomes: dict[str, ControllerOutcome]
    training: dict[str, list]
    networks: dict
    seconds: float
    test_path: object = field(repr=False, default=None)

    @property
    def e_fc_mm(self) -> float:
        return self.outcomes[FC].metrics.e_rms_cart_mm

    @property
    def e_nfc_mm(self) -> float:
        return self.outcomes[NFC].metrics.e_rms_cart_mm

    @property
    def ratio(self) -> float:
        return self.e_nfc_mm / self.e_fc_mm

    def goal(self) -> dict | None:
        """Goal checks against the paper (None when the case is not in Table 1)."""
        if self.case.paper is None:
            return None
        limit = GOAL_FRACTION * self.case.paper["e_fc_mm"]
        return {"e_fc_limit_mm": limit, "e_fc_met": self.e_fc_mm <= limit,
                "ratio_min": self.case.paper["ratio"], "ratio_met": self.ratio >= self.case.paper["ratio"]}

    def to_dict(self) -> dict:
        return {
            "label": self.case.label, "period_s": self.case.period,
            "nominal_friction": self.case.friction, "plant_parameters": self.case.plant_parameters,
            "e_fc_mm": self.e_fc_mm, "e_nfc_mm": self.e_nfc_mm, "ratio": self.ratio,
            "paper": self.case.paper, "goal": self.goal(),
            "controllers": {k: o.metrics.to_dict() for k, o in self.outcomes.items()},
            "training": self.training, "seconds": self.seconds,
        }


def trajectories(case: Case, setup: Setup):
    """(training trajectory, test trajectory) of a case."""
    from pycontrol.paths import Circle, TrainingCurve
    from pycontrol.trajectory import fixed_period

    train = fixed_period(TrainingCurve(setup.centre, setup.radius, harmonic=setup.harmonic),
                         period=case.period)
    test = fixed_period(Circle(setup.centre, setup.radius), period=case.period)
    return train, test


def nominal_model(case: Case, fmu) -> NominalModel:
    """The case's nominal model, its Coulomb sgn regularized like the plant's."""
    v_fric = float(case.plant_parameters.get("v_fric", fmu.parameters["v_fric"]))
    return NominalModel(case.friction, sign_smoothing=v_fric)


def _initial(nominal: NominalModel, train, setup: Setup, *, friction: bool, case: Case, seed: int = 0):
    s = train.sample(setup.dt)
    z = features(nominal, s.q, s.qd, s.qdd, friction=friction)
    metadata = {"case": case.key, "label": case.label, "plant_parameters": case.plant_parameters,
                "training_trajectory": {"curve": "training curve (eq. 19)", "centre": list(setup.centre),
                                        "radius": setup.radius, "harmonic": setup.harmonic,
                                        "period": case.period},
                "z_max_ratio": setup.z_max_ratio, "seed": seed}
    return initial_network(nominal, choose_z_max(z, ratio=setup.z_max_ratio), friction=friction,
                           metadata=metadata)


def run_case(case: Case, setup: Setup = Setup(), *, fmu) -> CaseResult:
    """Train the networks of ``case`` and score every controller on its circle.

    Parameters
    ----------
    case : the case.
    setup : shared options.
    fmu : an open :class:`pycontrol.plant.Fmu`.
    """
    start = time.perf_counter()
    nominal = nominal_model(case, fmu)
    train, test = trajectories(case, setup)
    params = case.plant_parameters
    tau_max = ctl.torque_limits(fmu, params)
    fit_options = dict(parameterization=setup.parameterization, ridge=setup.ridge)
    learned, training = {}, {}
    untrained = _initial(nominal, train, setup, friction=True, case=case)
    for label, friction in ((FC, True), (NFC, False)):
        start_net = untrained if friction else _initial(nominal, train, setup, friction=False, case=case)
        result = learn(start_net, train, params=params, rounds=setup.rounds, fmu=fmu, dt=setup.dt,
                       hold=setup.hold, **fit_options)
        learned[label], training[label] = result.network, result.summary()
    plan = {
        "taught data": ctl.TaughtData(),
        "MTD": ctl.ModifiedTaughtData(nominal),
        "nominal inverse": ctl.NominalInverse(nominal),
        UNTRAINED: ctl.GnnController(untrained, label=UNTRAINED),
        NFC: ctl.GnnController(learned[NFC], label=NFC),
        FC: ctl.GnnController(learned[FC], label=FC),
    }
    if setup.variants:
        plan.update(_variants(case, setup, nominal, untrained, train, params, fmu, learned, training))
    outcomes = {}
    for label, controller in plan.items():
        run = ctl.drive(controller, test, params=params, fmu=fmu, dt=setup.dt, hold=setup.hold)
        outcomes[label] = ControllerOutcome(label, run_metrics(run, tau_max=tau_max, path=test.path), run)
    return CaseResult(case=case, outcomes=outcomes, training=training, networks=learned,
                      seconds=time.perf_counter() - start, test_path=test.path)


def _variants(case, setup, nominal, untrained, train, params, fmu, learned, training) -> dict:
    """Beyond the paper, each beside the paper's form:

    * the nominal inverse dynamics plus a network of its residual (same eq. 16 form, the
      appendix's units with zero weights, trained on ``u - u_nominal``);
    * the paper's exact ``sgn`` in the friction input (our default regularizes it like the
      plant), with the patterns where |qd| < 5 v_fric dropped (there the plant's smooth
      Coulomb friction and the exact sgn disagree; without dropping them case 2 gives
      7.8e-3 mm, with it 9.2e-4 mm);
    * the same network fitted in stages: first each unit's own element only (the network
      stays a sum of one-input sub-networks), then all parameters from there.
    """
    out = {}
    z_max = untrained.z_max
    label = "nominal + GNN residual"
    start = initial_network(nominal, z_max, coefficients=np.zeros_like(z_max), metadata=untrained.metadata)
    result = learn(start, train, params=params, rounds=setup.rounds, fmu=fmu, dt=setup.dt, hold=setup.hold,
                   residual=True, parameterization=setup.parameterization, ridge=setup.ridge)
    learned[label], training[label] = result.network, result.summary()
    out[label] = ctl.ResidualGnn(result.network, label=label)
    label = "GNN-FC, exact sgn in f, |qd| < 5 v_fric dropped"
    exact = replace(nominal, sign_smoothing=0.0)
    start = initial_network(exact, z_max, metadata=untrained.metadata)
    result = learn(start, train, params=params, rounds=setup.rounds, fmu=fmu, dt=setup.dt, hold=setup.hold,
                   parameterization=setup.parameterization, ridge=setup.ridge,
                   min_speed=5 * nominal.sign_smoothing)
    learned[label], training[label] = result.network, result.summary()
    out[label] = ctl.GnnController(result.network, label=label)
    label = "GNN-FC, staged fit (own element first, then all)"
    result = learn(untrained, train, params=params, rounds=setup.rounds, fmu=fmu, dt=setup.dt,
                   hold=setup.hold, parameterization="staged", ridge=setup.ridge)
    learned[label], training[label] = result.network, result.summary()
    out[label] = ctl.GnnController(result.network, label=label)
    return out


# --- reporting -----------------------------------------------------------------------

#: Mismatch goal: GNN-FC's Cartesian E_rms at most this fraction of the nominal inverse's.
MISMATCH_GOAL = 0.1


@dataclass
class Table1Report:
    """Table 1, Fig. 9 and the mismatch case, with the setup that produced them."""

    setup: Setup
    table1: list[CaseResult]
    fig9: list[CaseResult]
    mismatch: CaseResult | None
    seconds: float

    def mismatch_gain(self) -> float | None:
        """Nominal inverse E_rms / GNN-FC E_rms on the mismatched plant."""
        if self.mismatch is None:
            return None
        o = self.mismatch.outcomes
        return o["nominal inverse"].metrics.e_rms_cart_mm / o[FC].metrics.e_rms_cart_mm

    def to_dict(self) -> dict:
        out = {case.case.key: case.to_dict() for case in self.table1}
        out["fig9"] = {case.case.key: case.to_dict() for case in self.fig9}
        if self.mismatch is not None:
            gain = self.mismatch_gain()
            out["mismatch"] = {**self.mismatch.to_dict(), "nominal_over_fc": gain,
                               "goal": {"nominal_over_fc_min": 1 / MISMATCH_GOAL,
                                        "met": gain >= 1 / MISMATCH_GOAL}}
        out["setup"] = asdict(self.setup)
        out["seconds"] = self.seconds
        return out

    def text(self) -> str:
        """The human-readable report (what the command prints)."""
        lines = ["Table 1: Cartesian E_rms [mm] on the 2 cm circle (the paper's formula with (x, y) "
                 "in place of (q1, q2))",
                 f"goal: E_fc <= {GOAL_FRACTION:g} x the paper's, E_nfc/E_fc >= the paper's", ""]
        head = (f"{'':8s}{'V_max':>7s}{'D':>8s}{'mu':>8s} | {'paper E_fc':>10s}{'E_nfc':>8s}{'ratio':>7s} | "
                f"{'ours E_fc':>10s}{'E_nfc':>10s}{'ratio':>9s} | goal")
        lines += [head, "-" * len(head)]
        for r in self.table1:
            p, g = r.case.paper, r.goal()
            vmax = _max_speed(r)
            friction = r.case.friction
            lines.append(f"{r.case.key:8s}{vmax:7.3f}{friction['D1']:8.3f}{friction['mu1']:8.4f} | "
                         f"{p['e_fc_mm']:10.4f}{p['e_nfc_mm']:8.4f}{p['ratio']:7.3f} | "
                         f"{r.e_fc_mm:10.2e}{r.e_nfc_mm:10.2e}{r.ratio:9.3g} | "
                         f"{'met' if g['e_fc_met'] and g['ratio_met'] else 'NOT MET'}")
        lines.append("(V_max: the circle's largest joint speed [rad/s]; D [N.m.s/rad], mu [N.m])")
        for group, title in ((self.table1, "Table 1 cases"), (self.fig9, "Fig. 9 friction variants"),
                             ([self.mismatch] if self.mismatch else [], "Learning must matter")):
            for r in group:
                lines += ["", f"{title} - {r.case.label} "
                                  f"(period {r.case.period:g} s, {r.seconds:.0f} s to run)",
                          _controller_table(r)]
                if r is self.mismatch:
                    gain = self.mismatch_gain()
                    lines.append(f"nominal inverse / GNN-FC = {gain:.3g} (goal >= {1 / MISMATCH_GOAL:g}: "
                                 f"{'met' if gain >= 1 / MISMATCH_GOAL else 'NOT MET'})")
        lines += ["", f"total {self.seconds:.0f} s"]
        return "\n".join(lines)

    def write(self, json_path: str | Path) -> list[Path]:
        """Write the JSON, the text report and the plots (beside the JSON); returns the paths."""
        json_path = Path(json_path)
        folder = json_path.parent
        folder.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(self.to_dict(), indent=1, default=_json_default) + "\n")
        written = [json_path]
        text_path = folder / (json_path.stem + ".txt")
        text_path.write_text(self.text() + "\n")
        written.append(text_path)
        for r in self.table1 + self.fig9 + ([self.mismatch] if self.mismatch else []):
            written += plot_case(r, folder)
            for label, net in r.networks.items():
                if label in (FC, NFC):
                    written.append(net.save(folder / "networks" / f"{r.case.key}_{label.lower()}.json"))
        return written


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON-serializable: {type(value)}")


def _max_speed(r: CaseResult) -> float:
    return float(np.abs(r.outcomes[FC].run.desired.qd).max())


def _controller_table(r: CaseResult) -> str:
    head = (f"  {'controller':44s}{'E_rms cart [mm]':>16s}{'E_rms joint [rad]':>19s}"
            f"{'max contour [mm]':>18s}{'max|tau|/tau_max':>18s}")
    rows = [head]
    for label, o in r.outcomes.items():
        m = o.metrics
        rows.append(f"  {label:44s}{m.e_rms_cart_mm:16.3e}{m.e_rms_joint_rad:19.3e}"
                    f"{m.contour_err_max_mm:18.3e}{max(m.torque_use):18.3f}")
    return "\n".join(rows)


def plot_case(r: CaseResult, folder: Path) -> list[Path]:
    """``<key>_contours.png`` (objective and actual contour per controller, error
    magnified) and ``<key>_errors.png`` (contour error over time)."""
    from pycontrol import report

    plt = report.plt
    labels = list(r.outcomes)
    cols = 3
    rows = math.ceil(len(labels) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.0 * rows), squeeze=False)
    for ax, label in zip(axes.ravel(), labels):
        run = r.outcomes[label].run
        objective, actual = run.desired.p, run.result.xy
        factor = report.auto_magnification(objective, {label: actual}, target=0.1)
        shown = report.magnified(objective, actual, factor)
        ax.plot(objective[:, 0] * 1e3, objective[:, 1] * 1e3, "k-", lw=2.5, alpha=0.3, label="objective")
        ax.plot(shown[:, 0] * 1e3, shown[:, 1] * 1e3, lw=1.0, label="actual")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{label}\nE_rms {r.outcomes[label].metrics.e_rms_cart_mm:.2e} mm, error x{factor:g}",
                     fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(labels):]:
        ax.set_visible(False)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"{r.case.label}: objective vs actual contour [mm]", fontsize=10)
    fig.tight_layout()
    paths = [report.save(fig, folder / f"{r.case.key}_contours.png")]
    errors = {label: contour_errors(r.test_path, o.run.result.xy) * 1e3 for label, o in r.outcomes.items()}
    t = next(iter(r.outcomes.values())).run.result.t
    figure = report.error_figure(t, errors, title=f"{r.case.label}: distance to the objective path")
    paths.append(report.save(figure, folder / f"{r.case.key}_errors.png"))
    return paths


def run_all(setup: Setup = Setup(), *, fmu=None, parts=("table1", "fig9", "mismatch"), cases=None,
            log=None) -> Table1Report:
    """Run Table 1's three cases, Fig. 9's friction variants and the mismatch case.

    Parameters
    ----------
    setup : shared options (Fig. 9 runs without the variants).
    fmu : an open :class:`pycontrol.plant.Fmu` or a path (default FMU, built if missing).
    parts : which of ``"table1"``, ``"fig9"``, ``"mismatch"`` to run.
    cases : if given, only the cases with these keys (e.g. ``("case3",)``) within ``parts``.
    log : callable taking one progress line (e.g. ``print``), or None.
    """
    from pycontrol import plant

    unknown = sorted(set(parts) - {"table1", "fig9", "mismatch"})
    if unknown:
        raise Table1Error(f"unknown part(s) {unknown}: expected table1, fig9, mismatch")
    groups = {"table1": list(TABLE1_CASES), "fig9": list(FIG9_CASES), "mismatch": [mismatch_case()]}
    if cases is not None:
        known = {c.key for group in groups.values() for c in group}
        wrong = sorted(set(cases) - known)
        if wrong:
            raise Table1Error(f"unknown case(s) {wrong}: expected some of {sorted(known)}")
        groups = {k: [c for c in group if c.key in cases] for k, group in groups.items()}
    groups = {k: (group if k in parts else []) for k, group in groups.items()}
    start = time.perf_counter()
    owner = fmu if isinstance(fmu, plant.Fmu) else plant.Fmu(fmu)
    try:
        def go(case, s):
            result = run_case(case, s, fmu=owner)
            if log:
                log(f"{case.key}: E_fc {result.e_fc_mm:.3e} mm, E_nfc {result.e_nfc_mm:.3e} mm "
                    f"({result.seconds:.0f} s)")
            return result

        table = [go(c, setup) for c in groups["table1"]]
        fig9 = [go(c, replace(setup, variants=False)) for c in groups["fig9"]]
        mismatch = [go(c, setup) for c in groups["mismatch"]]
    finally:
        if owner is not fmu:
            owner.close()
    return Table1Report(setup=setup, table1=table, fig9=fig9, mismatch=mismatch[0] if mismatch else None,
                        seconds=time.perf_counter() - start)
