"""The default learned controller's fit: identify the arm, then learn what is left.

``gnn`` commands a model of the arm plus a gated local correction
([pycontrol.learning.residual][pycontrol.learning.residual]). The model is the nominal one with its physical
parameters identified from the teaching patterns ([pycontrol.learning.identify][pycontrol.learning.identify]):
physics holds everywhere, so it is global and ungated. The correction learns what the
model's form lacks, where the patterns were, and fades outside them.

Each part is decided on training data alone: the patterns of one training motion are held
out (the last motion; with a single motion, the last quarter of it), the parts are fitted
on the others and judged on it by the command error (the weighted RMS of the model's
command minus the applied one, [command_error][pycontrol.learning.grounded.command_error]):

* identified or nominal parameters: the identified ones when they predict the held-out
  commands better (by ``MARGIN``);
* correction or none, and how far beyond the training envelope it holds (``MARGINS``): the
  correction with the margin that predicts the held-out commands best, when it improves
  on that model there.

The chosen parts are then fitted on all patterns. The test motion never decides anything.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from pycontrol.errors import ContourError
from pycontrol.learning.identify import IdentificationError, IdentifiedModel, identify

#: A part is taken when it cuts the held-out command error to this fraction or less.
MARGIN = 0.95
#: The correction's margins tried [half-ranges of the inputs]: how far outside the
#: training part's envelope it holds before fading, chosen by the held-out motion (which
#: goes where the others did not: its corners, its accelerations).
MARGINS = (0.0, 0.25, 0.5)


def motion_segments(patterns) -> np.ndarray:
    """Index (N,) of the motion segment each pattern belongs to: the patterns of one drive
    along one motion have increasing times; a new drive starts the clock again."""
    starts = np.concatenate([[False], np.diff(patterns.t) < 0])
    return np.cumsum(starts)


def split_holdout(patterns, motions: int):
    """(training part, held-out part): the last of ``motions`` training motions held out
    (every round's drive of it), or with one motion the last quarter of each drive."""
    segment = motion_segments(patterns)
    if motions > 1:
        held = segment % motions == motions - 1
    else:
        held = np.zeros(len(patterns.t), bool)
        for s in np.unique(segment):
            index = np.flatnonzero(segment == s)
            held[index[int(0.75 * len(index)):]] = True
    return _select(patterns, ~held), _select(patterns, held)


def _select(patterns, mask):
    return type(patterns)(patterns.t[mask], patterns.q[mask], patterns.qd[mask], patterns.qdd[mask],
                          patterns.u[mask], patterns.valid[mask], source=patterns.source)


def command_error(u_model: np.ndarray, patterns) -> float:
    """RMS over both joints of ``(u_model - u) / rms(u - q)`` on the valid samples (each
    joint weighed by its own command beyond its angle; a joint without one left out) [1]."""
    out = []
    for j in range(2):
        rows = patterns.valid[:, j]
        if not rows.any():
            continue
        scale = np.sqrt(np.mean((patterns.u[rows, j] - patterns.q[rows, j]) ** 2))
        out.append(np.mean(((u_model[rows, j] - patterns.u[rows, j]) / scale) ** 2))
    return float(np.sqrt(np.mean(out)))


def _model_command(model, patterns) -> np.ndarray:
    return model.inverse(patterns.q, patterns.qd, patterns.qdd)["u"]


def _network_command(network, patterns) -> np.ndarray:
    out = network.evaluate(patterns.q, patterns.qd, patterns.qdd)
    return out["u_nominal"] + out["c"]


def _equation_error(model, patterns, motions: int):
    """The identification of equation error: ``part -> IdentifiedModel`` for the parts
    ``"training"`` (without the held-out motion) and ``"all"``."""
    def identify_part(part: str, metadata: dict | None = None):
        data = split_holdout(patterns, motions)[0] if part == "training" else patterns
        return identify(model, data, metadata=metadata)
    return identify_part


@dataclass(frozen=True)
class Judge:
    """How the held-out part judges the identified model against the nominal one.

    Attributes
    ----------
    errors : callable
        ``(models) -> list of float``: each model's error on the held-out part (lower is
        better; the identification is kept at ``MARGIN`` times the nominal model's or less).
    measure : str
        What the error is, for the console and the record.
    """

    errors: Callable
    measure: str


def _command_judge(held) -> Judge:
    """The default judge: [command_error][pycontrol.learning.grounded.command_error] on the
    held-out patterns."""
    return Judge(lambda models: [command_error(_model_command(m, held), held) for m in models],
                 "command error on the held-out patterns")


def _json(error: float) -> float | None:
    """A held-out error as the record keeps it: None for one that is not finite (a model
    whose simulation diverged from the log)."""
    return float(error) if math.isfinite(error) else None


def _decision_line(use: bool, errors: list[float], judge: Judge) -> str:
    """The console line of the identification's held-out decision."""
    nominal, identified = errors
    verdict = "kept" if use else "not kept, the nominal parameters used"
    return (f"identification {verdict}: {judge.measure} {identified:.3g} against {nominal:.3g} for the nominal "
            f"model (kept at {MARGIN:g} x or less)")


def fit_grounded(model, patterns, *, motions: int, units: int, metadata: dict | None = None, log=None,
                 identify_part=None, judge: Judge | None = None):
    """Identify, decide and fit the default learned controller's network.

    Parameters
    ----------
    model : the nominal model (the start of the identification).
    patterns : the teaching patterns of the actual plant, drive after drive.
    motions : how many training motions the patterns cycle through (the held-out one is the last).
    units : units per input of the correction.
    log : callable taking warning lines (parameters the data cannot identify), or None.
    identify_part : ``(part, metadata=None) -> IdentifiedModel`` for the parts
        ``"training"`` (the held-out motion left out, as ``split_holdout`` splits) and
        ``"all"``; default: equation error on the patterns (logs:
        [log_identification][pycontrol.learning.output_error.log_identification]).
    judge : Judge, optional
        How the held-out part judges the identification; default the command error on the
        held-out patterns.

    Returns
    -------
    (network, record): the [GatedResidualNetwork][pycontrol.learning.residual.GatedResidualNetwork] on the
    chosen model (its ``nominal_parameters`` are that model's; zero correction when none is
    chosen; ``metadata["identification"]`` the identification on all patterns), and a
    JSON-ready record of the decisions with their held-out errors.
    """
    from pycontrol.learning.residual import fit_residual

    identify_part = identify_part or _equation_error(model, patterns, motions)
    train, held = split_holdout(patterns, motions)
    record = {"held_out": {"patterns": int(len(held.t)), "motion": motions - 1 if motions > 1 else "last quarter"}}
    if not held.valid.any():
        from pycontrol.learning.patterns import TrainingError

        part = f"the last of the {motions} motions or logs" if motions > 1 else "the last quarter of the data"
        raise TrainingError(f"the held-out part ({part}, {len(held.t)} patterns) has no sample below the torque "
                            "limits: nothing to judge the identification and the correction by; put last a motion "
                            "or log on which the arm does not saturate")
    judge = judge or _command_judge(held)
    identified, trial_base = None, model
    try:
        trial = identify_part("training")
        nominal_error, trial_error = judge.errors([model, trial.model])
        use = trial_error <= MARGIN * nominal_error
        record["identification"] = {"held_out_error": {"nominal": _json(nominal_error), "identified": _json(trial_error)},
                                    "measure": judge.measure, "chosen": bool(use), "method": trial.method}
        if log:
            log(_decision_line(use, [nominal_error, trial_error], judge))
        if use:
            trial_base = trial.model
            identified = identify_part("all", dict(metadata or {}))
    except IdentificationError as exc:
        record["identification"] = {"chosen": False, "reason": str(exc)}
    if identified is not None:
        record["identification"].update(held=identified.held, base=list(identified.base))
        if log:
            for name, why in identified.held.items():
                log(held_line(identified, name, why))
    base = identified.model if identified is not None else model
    # both candidates from the training part alone, judged on the held-out part: the model
    # identified without it, and that model with a correction fitted without it
    base_error = command_error(_model_command(trial_base, held), held)
    by_margin, margin = {}, MARGINS[-1]
    try:
        for candidate in MARGINS:  # fitted once: the margin only changes the gate
            trial_net = trial_net if by_margin else fit_residual(trial_base, train, units=units, margin=candidate)[0]
            trial_net = replace(trial_net, margin=candidate)
            by_margin[candidate] = command_error(_network_command(trial_net, held), held)
        margin = min(by_margin, key=lambda m: (by_margin[m], -m))
        corrected_error = by_margin[margin]
        use = corrected_error <= MARGIN * base_error
    except ContourError as exc:  # too few patterns for the correction: the model alone
        corrected_error, use = None, False
        record["correction_error"] = str(exc)
    record["correction"] = {"held_out_error": {"model": base_error, "corrected": corrected_error,
                                               "by_margin": {str(m): e for m, e in by_margin.items()}},
                            "margin": margin, "chosen": bool(use)}
    if log:
        shown = "none fitted" if corrected_error is None else f"{corrected_error:.3g}"
        log(f"local correction {'kept' if use else 'not kept'}: command error on the held-out patterns {shown} "
            f"(margin {margin:g} of a training range, the best on them of {', '.join(f'{m:g}' for m in MARGINS)}) "
            f"against {base_error:.3g} for the {'identified' if identified is not None else 'nominal'} model alone "
            f"(kept at {MARGIN:g} x or less)")
    meta = dict(metadata or {})
    if identified is not None:
        meta["identification"] = identified.to_dict()
    network, fit_record = fit_residual(base, patterns, units=units, margin=margin, metadata=meta)
    if not use:  # the correction dropped: what is left is the whole residual, not the dropped fit's
        network = replace(network, regressor_weights=np.zeros_like(network.regressor_weights),
                          unit_weights=np.zeros_like(network.unit_weights))
        fit_record = {**fit_record, "correction": "not kept", "joints": [
            {**joint, "rms_left": joint["rms_target"], "rms_left_of_the_dropped_fit": joint["rms_left"]}
            for joint in fit_record["joints"]]}
    record["fit"] = fit_record
    return network, record


def identified_model(model, patterns, *, motions: int, metadata: dict | None = None, log=None,
                     identify_part=None, judge: Judge | None = None) -> IdentifiedModel:
    """The ``identified`` controller's model: the identification on all patterns, kept
    only where it predicts the held-out motion better than the nominal model (else the
    nominal parameters, with the reason in ``metadata["decision"]``); ``identify_part``
    and ``judge`` as in [fit_grounded][pycontrol.learning.grounded.fit_grounded]."""
    identify_part = identify_part or _equation_error(model, patterns, motions)
    train, held = split_holdout(patterns, motions)
    judge = judge or _command_judge(held)
    trial = identify_part("training")
    nominal_error, trial_error = judge.errors([model, trial.model])
    decision = {"held_out_error": {"nominal": _json(nominal_error), "identified": _json(trial_error)},
                "measure": judge.measure, "chosen": bool(trial_error <= MARGIN * nominal_error)}
    if log:
        log(_decision_line(decision["chosen"], [nominal_error, trial_error], judge))
    result = identify_part("all", {**(metadata or {}), "decision": decision})
    if log:
        for name, why in result.held.items():
            log(held_line(result, name, why))
    if not decision["chosen"]:
        result = replace(result, parameters=dict(result.start), base=(), standard_errors={}, determined={})
    return result


def held_line(identified: IdentifiedModel, name: str, why: str) -> str:
    """The console line of a parameter the identification held: at its nominal value, or
    (output error) where the fit of every parameter left it.

    Parameters
    ----------
    identified : IdentifiedModel
        The identification.
    name : str
        The parameter held.
    why : str
        The reason (from ``identified.held``).
    """
    value, start = identified.parameters[name], identified.start[name]
    at = (f"its nominal value {start:.6g}" if math.isclose(value, start, rel_tol=1e-9)
          else f"{value:.6g} (nominal {start:.6g}; where the fit of every parameter left it)")
    return f"identification: {name} held at {at}: {why}"
