"""Tracking metrics of a run: the paper's E_rms in joint and Cartesian form, contour error,
torque use.

The paper's formula (IV.3), over the N samples of the objective and actual motion::

    E_rms = sqrt( sum_k [(q1d_k - q1_k)^2 + (q2d_k - q2_k)^2] ) / sqrt(2 N)

is written in joint angles [rad] but its values are reported in mm (Table 1); we report
both: :func:`e_rms` on (q1, q2) [rad] and on the tool point (x, y) [m, shown in mm], the
latter being the one to compare with Table 1.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from pycontrol.errors import ContourError


class MetricsError(ContourError):
    """Inputs to a metric have the wrong shape or are not finite."""


def _pair(name: str, a) -> np.ndarray:
    a = np.asarray(a, float)
    if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] == 0:
        raise MetricsError(f"{name} must be (N, 2) with N > 0, got shape {a.shape}")
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        raise MetricsError(f"{name} has non-finite values, first at (sample, column) {bad[0].tolist()}")
    return a


def e_rms(objective, actual) -> float:
    """The paper's E_rms between two (N, 2) signals, in their own unit."""
    objective, actual = _pair("objective", objective), _pair("actual", actual)
    if objective.shape != actual.shape:
        raise MetricsError(f"objective {objective.shape} and actual {actual.shape} differ in shape")
    return float(np.sqrt(np.sum((objective - actual) ** 2)) / np.sqrt(2 * objective.shape[0]))


def contour_errors(path, points) -> np.ndarray:
    """Distance (N,) [m] from each actual point (N, 2) [m] to the objective path
    (``path.distance(points)`` of :mod:`pycontrol.motion.paths`)."""
    points = _pair("points", points)
    d = np.asarray(path.distance(points), float).ravel()
    if d.shape != (points.shape[0],) or not np.all(np.isfinite(d)):
        raise MetricsError(f"path.distance returned {d.shape}, expected ({points.shape[0]},) finite")
    return d


def torque_use(tau, tau_max) -> np.ndarray:
    """max_k |tau_j,k| / tau_max_j per joint, (2,); 1.0 means the limit was reached."""
    tau = _pair("tau", tau)
    tau_max = np.asarray(tau_max, float)
    if tau_max.shape != (2,) or np.any(~np.isfinite(tau_max)) or np.any(tau_max <= 0):
        raise MetricsError(f"tau_max must be two finite numbers > 0, got {tau_max!r}")
    return np.abs(tau).max(axis=0) / tau_max


@dataclass
class TrackingMetrics:
    """Metrics of one run.

    Attributes
    ----------
    e_rms_joint_rad : the paper's E_rms on (q1, q2) [rad].
    e_rms_cart_mm : the same on the tool point (x, y) [mm] (compare with Table 1).
    contour_err_max_mm : max distance from the actual tool point to the objective path [mm]
        (None when no path was given).
    torque_use : max |tau_j| / tau_max_j per joint.
    """

    e_rms_joint_rad: float
    e_rms_cart_mm: float
    contour_err_max_mm: float | None
    torque_use: tuple[float, float]

    def to_dict(self) -> dict:
        return asdict(self)


def tracking_metrics(*, q_objective, q_actual, p_objective, p_actual, tau, tau_max,
                     path=None) -> TrackingMetrics:
    """All metrics of a run.

    Parameters
    ----------
    q_objective, q_actual : (N, 2) [rad] objective and actual joint angles at the same instants.
    p_objective, p_actual : (N, 2) [m] objective and actual tool points.
    tau : (N, 2) [N.m] motor torque; tau_max : (2,) [N.m] its limits.
    path : the objective path (with ``distance(points)``), for the contour error.
    """
    contour = None if path is None else float(contour_errors(path, p_actual).max() * 1e3)
    return TrackingMetrics(e_rms_joint_rad=e_rms(q_objective, q_actual),
                           e_rms_cart_mm=e_rms(p_objective, p_actual) * 1e3,
                           contour_err_max_mm=contour,
                           torque_use=tuple(float(v) for v in torque_use(tau, tau_max)))


def run_metrics(run, *, tau_max, path=None) -> TrackingMetrics:
    """:func:`tracking_metrics` of a :class:`pycontrol.control.controllers.Run`."""
    return tracking_metrics(q_objective=run.desired.q, q_actual=run.result.q, p_objective=run.desired.p,
                            p_actual=run.result.xy, tau=run.result.tau, tau_max=tau_max, path=path)
