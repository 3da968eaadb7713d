"""Pictures a person can trust at a glance: contours with the error magnified, error over
time, torque against its limit. Pure functions of arrays; they return matplotlib figures
and never show them. They are :class:`matplotlib.figure.Figure` objects made without
pyplot, so they need no display and leave the user's matplotlib backend alone (saving a
PNG uses the Agg canvas whatever the backend).

A time series is drawn through the samples that set its pixels
([`fit_to_pixels`][pycontrol.experiment.report.fit_to_pixels]): the picture of all of
them, from at most four points per pixel column (an eighth of a 10 s run's samples). A
contour is drawn through all its samples (matplotlib's path simplification, within 1/9
pixel, is the reduction it needs): its lines are not what a contour picture costs, its
panels' text and ticks are.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure


#: The resolution [dots per inch] ``save`` writes the pictures at: the time series'
#: figures are made at it, their lines reduced to its pixel columns.
DPI = 120


def pixel_column_extremes(px: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The samples a line needs to cover the pixels all its samples cover: of each run of
    consecutive samples in one pixel column, the first, the lowest, the highest and the last.

    Drawn in order, they make the same picture: within a column the dropped samples lie
    between the lowest and the highest kept one, on the vertical the kept ones span, and
    the line enters and leaves each column at the same samples (the M4 reduction of line
    charts, Jugel et al., VLDB 2014). NaN samples, which break a line, are kept with their
    neighbours.

    Parameters
    ----------
    px : numpy.ndarray
        (N,) the samples' horizontal place [pixels] (sample k is in column ``floor(px[k])``),
        e.g. non-decreasing for a time series drawn against time.
    y : numpy.ndarray
        (N,) the samples' values, in any unit that maps to the vertical monotonically (the
        data of a linear or a logarithmic axis).

    Returns
    -------
    numpy.ndarray
        Increasing indices into ``px`` and ``y``, the first and the last sample among them:
        at most four per run, so at most about four per pixel column for a time series.
    """
    px, y = np.asarray(px, dtype=float), np.asarray(y, dtype=float)
    n = len(px)
    if n == 0:
        return np.arange(0)
    column = np.floor(px)
    first = np.flatnonzero(np.r_[True, column[1:] != column[:-1]])  # of each run
    counts = np.diff(np.r_[first, n])
    kept = [first, first + counts - 1]
    for extreme in (np.fmin, np.fmax):  # of the numbers: NaN ignored
        at = np.flatnonzero(y == np.repeat(extreme.reduceat(y, first), counts))
        run = np.searchsorted(first, at, side="right")
        kept.append(at[np.r_[True, run[1:] != run[:-1]]])  # the first sample at the extreme
    gaps = np.flatnonzero(np.isnan(y))
    kept.append(np.clip(np.r_[gaps - 1, gaps, gaps + 1], 0, n - 1))
    return np.unique(np.concatenate(kept))


def fit_to_pixels(fig: Figure, *, best: tuple = ()) -> Figure:
    """Reduce each data line of a figure of time series to the samples that set its pixels
    at the figure's dpi
    ([`pixel_column_extremes`][pycontrol.experiment.report.pixel_column_extremes]; this
    module's figures are made at ``DPI``).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        Every line in and the margins set: the limits and the pixel columns are final.
        Lines in other coordinates (``axhline``) are left as they are.
    best : tuple of matplotlib.legend.Legend
        The legends at ``loc="best"``: pinned first where all the samples put them
        (matplotlib puts such a legend where it covers the fewest samples, and would
        count the kept ones).

    Returns
    -------
    matplotlib.figure.Figure
        ``fig``.
    """
    from matplotlib.backends.backend_agg import RendererAgg

    for ax in fig.axes:
        ax.get_xlim()  # settles the limits (both axes) as a draw would: the pixels below are the drawn ones
    for legend in best:
        box = legend.get_window_extent(RendererAgg(int(fig.bbox.width), int(fig.bbox.height), fig.dpi))
        anchor = legend.get_bbox_to_anchor()
        legend.set_loc(((box.x0 - anchor.x0) / anchor.width, (box.y0 - anchor.y0) / anchor.height))
    for ax in fig.axes:
        for line in ax.get_lines():
            if line.get_transform() is not ax.transData:
                continue
            xy = np.asarray(line.get_xydata(), dtype=float)
            keep = pixel_column_extremes(ax.transData.transform(xy)[:, 0], xy[:, 1])
            line.set_data(xy[keep, 0], xy[keep, 1])
    return fig


def magnified(objective: np.ndarray, actual: np.ndarray, factor: float) -> np.ndarray:
    """Actual points with their deviation from the objective magnified ``factor`` times,
    as in the paper's figures: ``objective + factor * (actual - objective)``, (N, 2) [m]."""
    objective, actual = np.asarray(objective, float), np.asarray(actual, float)
    return objective + factor * (actual - objective)


def auto_magnification(objective: np.ndarray, runs: dict[str, np.ndarray], *, target: float = 0.1) -> float:
    """A round magnification (1, 2, 5 x 10^k) that makes the largest deviation of any run
    about ``target`` times the contour's size."""
    size = float(np.ptp(objective, axis=0).max()) or 1.0
    worst = max((float(np.linalg.norm(a - objective, axis=1).max()) for a in runs.values()), default=0.0)
    if worst <= 0:
        return 1.0
    raw = target * size / worst
    if raw <= 1:
        return 1.0
    exponent = np.floor(np.log10(raw))
    mantissa = max(m for m in (1, 2, 5) if m * 10 ** exponent <= raw)
    return float(mantissa * 10 ** exponent)


def contour_figure(objective: np.ndarray, runs: dict[str, np.ndarray], *, title: str = "",
                   factor: float | None = None, cols: int = 3, contour_max_mm: dict[str, float] | None = None):
    """Objective contour and each run's actual contour, one panel per run, each with its
    deviation magnified (the factor in the panel's title) as in the paper's figures. The
    title gives the run's largest tracking error |p_d(t) - p(t)|, the distance to where the
    arm should be at that instant (what is drawn magnified), and, given ``contour_max_mm``
    (name -> [mm]), the largest contour error beside it, the table's measure
    (docs/measures.md).

    Parameters
    ----------
    objective : (N, 2) objective tool points [m] at the sample times.
    runs : controller name -> (N, 2) actual tool points [m] at the same times.
    factor : one magnification for all panels; default per panel :func:`auto_magnification`.
    contour_max_mm : dict or None
        Controller name to its largest contour error [mm], shown beside the tracking error.
    """
    import math

    names = list(runs)
    cols = min(cols, max(len(names), 1))
    grid_rows = math.ceil(len(names) / cols)
    fig = Figure(figsize=(4.2 * cols, 4.0 * grid_rows))
    axes = fig.subplots(grid_rows, cols, squeeze=False)
    for ax, name in zip(axes.ravel(), names):
        actual = np.asarray(runs[name], float)
        k = auto_magnification(objective, {name: actual}) if factor is None else factor
        worst = float(np.linalg.norm(actual - objective, axis=1).max()) * 1e3
        shown = magnified(objective, actual, k)
        ax.plot(objective[:, 0] * 1e3, objective[:, 1] * 1e3, "k-", lw=2.5, alpha=0.3, label="objective")
        ax.plot(shown[:, 0] * 1e3, shown[:, 1] * 1e3, lw=1.0, label="actual")
        ax.set_aspect("equal", adjustable="datalim")
        contour = "" if contour_max_mm is None or name not in contour_max_mm else \
            f"\nlargest contour error {contour_max_mm[name]:.3g} mm (to the path)"
        ax.set_title(f"{name}\nlargest tracking error {worst:.3g} mm, shown x{k:g}{contour}", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_xlabel("x [mm]", fontsize=7)
        ax.set_ylabel("y [mm]", fontsize=7)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(names):]:
        ax.set_visible(False)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"{title}: objective vs actual contour".strip(": "), fontsize=10)
    # fixed margins (tight_layout costs 0.3 s a figure): 0.95 in above the panels for the
    # figure's title and the panels' three-line titles
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.08, top=1 - 0.95 / (4.0 * grid_rows), wspace=0.35, hspace=0.6)
    return fig


def error_figure(t: np.ndarray, errors: dict[str, np.ndarray], *, title: str = "",
                 ylabel: str = "contour error [mm]"):
    """Error over time per controller; ``errors`` name -> (N,) values (log scale)."""
    fig = Figure(figsize=(7.0, 3.6), dpi=DPI)
    ax = fig.subplots()
    for name, e in errors.items():
        ax.semilogy(t, np.maximum(np.abs(e), 1e-9), lw=1, label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    legend = ax.legend(fontsize=8)
    fig.subplots_adjust(left=0.11, right=0.97, bottom=0.13, top=0.91)  # fixed margins: tight_layout costs 0.3 s a figure
    return fit_to_pixels(fig, best=(legend,))


def torque_figure(t: np.ndarray, torques: dict[str, np.ndarray], tau_max, *, planned=None, title: str = ""):
    """Motor torque (N, 2) [N.m] per controller against the plant's limits ``tau_max`` (2,)
    (its saturation, red dashed) and the limits the trajectory was planned within,
    ``planned`` (2,) (``limits.tau_max`` of the paper and optimal laws, grey dotted; None:
    a law that plans without them)."""
    fig = Figure(figsize=(7.0, 5.0), dpi=DPI)
    axes = fig.subplots(2, 1, sharex=True)
    for j, ax in enumerate(axes):
        for name, tau in torques.items():
            ax.plot(t, tau[:, j], lw=1, label=name)
        for sign in (1, -1):
            ax.axhline(sign * tau_max[j], color="r", ls="--", lw=1,
                       label="plant limit (saturation)" if sign == 1 else None)
            if planned is not None:
                same = " = the plant's" if float(planned[j]) == float(tau_max[j]) else ""
                ax.axhline(sign * planned[j], color="0.35", ls=":", lw=1.4,
                           label=f"planned within (limits.tau_max{same})" if sign == 1 else None)
        ax.set_ylabel(f"tau{j + 1} [N.m]")
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10, y=0.99)
    # the legend above the curves, not over them (it hid the planned limits)
    axes[0].legend(fontsize=7, loc="lower left", bbox_to_anchor=(0.0, 1.02), ncol=3, borderaxespad=0.0,
                   frameon=False)
    axes[1].set_xlabel("t [s]")
    fig.subplots_adjust(left=0.11, right=0.97, bottom=0.10, top=0.80, hspace=0.12)  # fixed margins: tight_layout costs 0.3 s a figure
    return fit_to_pixels(fig)


def save(fig, path: str | Path) -> Path:
    """Write ``fig`` as PNG at ``DPI``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def coverage_figure(t: np.ndarray, errors: dict[str, np.ndarray], distance: np.ndarray, *, gate=None,
                    margin: float | None = None, title: str = ""):
    """Where a learned controller can be trusted, along the motion.

    Parameters
    ----------
    t : (N,) [s] sample times.
    errors : controller name -> (N,) contour error [mm].
    distance : (N,) the motion's distance from the training envelope (the largest over
        inputs and joints, in half-ranges of the input; 0 inside).
    gate : (N, 2) the gated network's gate per joint (1: full correction), or None.
    margin : the gate's margin [half-ranges], drawn on the distance axis.
    """
    fig = Figure(figsize=(7.5, 5.2), dpi=DPI)
    top, bottom = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    for name, e in errors.items():
        top.semilogy(t, np.maximum(np.abs(e), 1e-9), lw=1, label=name)
    top.set_ylabel("contour error [mm]")
    top.grid(alpha=0.3, which="both")
    legend = top.legend(fontsize=8)
    top.set_title(title)
    inside = distance <= 0
    bottom.fill_between(t, 0, 1, where=inside, color="tab:green", alpha=0.15, lw=0,
                        transform=bottom.get_xaxis_transform(), label="inside the envelope")
    bottom.plot(t, distance, color="k", lw=1, label="distance outside [training ranges]")
    if margin is not None:
        bottom.axhline(margin, color="k", ls=":", lw=0.8, label=f"margin {margin:g}")
    if gate is not None:
        for j in range(gate.shape[1]):
            bottom.plot(t, gate[:, j], lw=1, ls="--", label=f"gate, joint {j + 1}")
    bottom.set_xlabel("t [s]")
    bottom.set_ylabel("envelope")
    bottom.grid(alpha=0.3)
    bottom.set_ylim(-0.05, 1.6 * max(1.0, float(np.max(distance, initial=0.0))))  # room for the legend
    bottom.legend(fontsize=7, loc="upper left", ncol=3)
    fig.subplots_adjust(left=0.10, right=0.97, bottom=0.10, top=0.93, hspace=0.10)  # fixed margins: tight_layout costs 0.3 s a figure
    return fit_to_pixels(fig, best=(legend,))


def identification_figure(identified, plant: dict | None = None, *, title: str = ""):
    """The identified parameters beside the nominal and the plant values, in one picture.

    Top: each base parameter relative to its nominal value, with its standard error as
    an error bar (two standard errors), and the plant's value where ``plant`` (name ->
    value) gives it. Bottom: the model's coefficients the data determine
    (:func:`pycontrol.learning.identify.coefficients`), relative to the nominal model's,
    beside the plant's. ``identified``: a :class:`pycontrol.learning.identify.IdentifiedModel`.
    """
    from pycontrol.learning.identify import coefficients
    from pycontrol.model.dynamics import NominalModel

    fig = Figure(figsize=(8.0, 5.6))
    top, bottom = fig.subplots(2, 1)
    names = list(identified.base)
    x = np.arange(len(names))
    start = np.array([identified.start[n] for n in names])
    scale = np.where(start != 0, np.abs(start), 1.0)  # a parameter that starts at 0: shown in its units
    value = np.array([identified.parameters[n] for n in names])
    error = np.array([identified.standard_errors[n] for n in names])
    top.axhline(1.0, color="0.6", lw=0.8)
    top.errorbar(x, np.where(start != 0, value / scale, value), yerr=2 * error / scale, fmt="o", ms=4, capsize=3,
                 label="identified (+- 2 standard errors)")
    top.plot(x, np.where(start != 0, 1.0, 0.0), "_", ms=14, color="k", label="nominal")
    if plant:
        truth = np.array([plant.get(n, identified.start[n]) for n in names])
        top.plot(x, np.where(start != 0, truth / scale, truth), "x", color="tab:red", label="plant")
    top.set_xticks(x, [n + ("" if s != 0 else " [SI]") for n, s in zip(names, start)], rotation=45, fontsize=7)
    top.set_ylabel("value / nominal")
    top.grid(alpha=0.3)
    top.legend(fontsize=7)
    top.set_title(title, fontsize=9)
    determined = list(identified.determined)
    nominal_c = coefficients(NominalModel(identified.start, sign_smoothing=identified.sign_smoothing))
    got = identified.coefficients()
    xc = np.arange(len(determined))
    bottom.axhline(1.0, color="0.6", lw=0.8)
    bottom.errorbar(xc, [got[n] / nominal_c[n] for n in determined],
                    yerr=[2 * identified.determined[n] / abs(nominal_c[n]) for n in determined], fmt="o", ms=4,
                    capsize=3, label="identified")
    bottom.plot(xc, np.ones(len(xc)), "_", ms=14, color="k", label="nominal")
    if plant:
        true_c = identified.coefficients({k: v for k, v in plant.items() if k in identified.start})
        bottom.plot(xc, [true_c[n] / nominal_c[n] for n in determined], "x", color="tab:red", label="plant")
    bottom.set_xticks(xc, determined, rotation=45, fontsize=7)
    bottom.set_ylabel("coefficient / nominal")
    bottom.grid(alpha=0.3)
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.16, top=0.94, hspace=0.75)
    return fig
