"""Pictures of a sweep: each metric against the swept parameters, per controller.

* one axis (a grid of one parameter): a line per controller;
* two grid axes: a heat map per controller, every cell labelled with its value;
* anything else (samples, three or more axes): per independent parameter a panel of
  every point's value, a colour per controller.

Errors span decades, so metric axes and colours are logarithmic, and so is a parameter
axis whose positive values span 100x or more. Failed points are left out (heat map:
grey, marked "failed"); saturated ones (a torque at the plant's limit) are ringed in red
(heat map: "sat." under the value). Matplotlib :class:`~matplotlib.figure.Figure` objects without
pyplot, as in :mod:`pycontrol.experiment.report`.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.ticker import NullLocator

from pycontrol.experiment.registry import label

#: Metric -> (file stem, axis title).
PLOTTED = {"e_rms_cart_mm": ("e_rms_cart_mm", "Cartesian E_rms [mm]"),
           "contour_err_max_mm": ("contour_err_max_mm", "largest contour error [mm]")}


def _numeric(values: list) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _log_scale(values: list) -> bool:
    return _numeric(values) and min(values) > 0 and max(values) >= 100 * min(values)


def _positions(values: list) -> tuple[list, list[str] | None]:
    """Plot positions of parameter values: the numbers, or 0, 1, ... with labels."""
    if _numeric(values):
        return list(values), None
    return list(range(len(values))), [str(v) for v in values]


def _mark_saturated(ax, x: list, rows: list[dict], metric: str, *, labelled: list) -> None:
    """A red ring on each point of ``rows`` (at positions ``x``) that saturated; the first
    ring drawn on ``ax`` carries the legend entry (``labelled``: a one-item flag list)."""
    hit = [(xi, r[metric]) for xi, r in zip(x, rows) if r.get("saturated") and r[metric] is not None]
    if hit:
        ax.plot(*zip(*hit), "o", ms=10, mfc="none", mec="red", mew=1.4,
                label=None if labelled[0] else "saturated (torque at its limit)")
        labelled[0] = True


def _by_controller(rows: list[dict], metric: str) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for row in rows:
        out.setdefault(row["controller"], []).append(row)
    return out


def _line_figure(spec, rows: list[dict], metric: str, title: str) -> Figure:
    (axis,) = spec.axes
    levels = [p.values[axis] for p in spec.points]
    x, ticks = _positions(levels)
    fig = Figure(figsize=(7.0, 4.2))
    ax = fig.subplots()
    labelled = [False]
    for controller, own in _by_controller(rows, metric).items():
        y = [np.nan if r[metric] is None else r[metric] for r in own]
        ax.plot(x, y, "o-", lw=1.2, label=label(controller))
        _mark_saturated(ax, x, own, metric, labelled=labelled)
    if _log_scale(levels):
        ax.set_xscale("log")
    if ticks:
        ax.set_xticks(x, ticks)
    ax.set_yscale("log")
    ax.set_xlabel(_axis_label(spec, axis))
    ax.set_ylabel(title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(f"{spec.name}: {title}")
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.13, top=0.91)  # fixed margins: tight_layout costs 0.3 s a figure
    return fig


def _axis_label(spec, axis: str) -> str:
    """``plant.D1 = plant.D2``: the axis and the parameters that follow it."""
    return " = ".join([axis, *(f for f, leader in spec.sweep.together.items() if leader == axis)])


def _heat_figure(spec, rows: list[dict], metric: str, title: str) -> Figure:
    first, second = spec.axes
    rows_of = _by_controller(rows, metric)
    n1, n2 = spec.grid_shape
    levels1 = [spec.points[i * n2].values[first] for i in range(n1)]
    levels2 = [spec.points[j].values[second] for j in range(n2)]
    grids = {c: np.array([np.nan if r[metric] is None else r[metric] for r in own], float).reshape(n1, n2)
             for c, own in rows_of.items()}
    positive = np.concatenate([g[np.isfinite(g) & (g > 0)] for g in grids.values()])
    # one logarithmic colour scale for every controller, so that colours compare across panels
    norm = LogNorm(positive.min(), positive.max()) if positive.size and positive.min() < positive.max() else None
    cols = min(len(grids), 2)
    nrows = math.ceil(len(grids) / cols)
    fig = Figure(figsize=(5.0 * cols + 1.2, 4.2 * nrows), layout="constrained")
    axes = fig.subplots(nrows, cols, squeeze=False)
    for ax, (controller, grid) in zip(axes.ravel(), grids.items()):
        # rows of the image: the second parameter upwards; columns: the first
        image = ax.imshow(np.where(grid > 0, grid, np.nan).T, origin="lower", cmap="viridis", norm=norm,
                          aspect="auto")
        ax.set_facecolor("0.8")
        for i in range(n1):
            for j in range(n2):
                value = grid[i, j]
                text = "failed" if not np.isfinite(value) else f"{value:.2g}"
                if rows_of[controller][i * n2 + j].get("saturated"):
                    text += "\nsat."
                ax.text(i, j, text, ha="center", va="center", fontsize=7,
                        color="k" if not np.isfinite(value) or norm is None or norm(value) > 0.6 else "w")
        ax.set_xticks(range(n1), [f"{v:g}" if _numeric([v]) else str(v) for v in levels1], fontsize=7)
        ax.set_yticks(range(n2), [f"{v:g}" if _numeric([v]) else str(v) for v in levels2], fontsize=7)
        ax.set_xlabel(_axis_label(spec, first), fontsize=8)
        ax.set_ylabel(_axis_label(spec, second), fontsize=8)
        ax.set_title(label(controller), fontsize=9)
    for ax in axes.ravel()[len(grids):]:
        ax.set_visible(False)
    fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.8).set_label(title, fontsize=8)
    fig.suptitle(f"{spec.name}: {title}", fontsize=10)
    return fig


def _scatter_figure(spec, rows: list[dict], metric: str, title: str) -> Figure:
    by_point = {p.name: p for p in spec.points}
    fig = Figure(figsize=(4.6 * len(spec.axes), 4.0))
    axes = fig.subplots(1, len(spec.axes), squeeze=False)[0]
    for ax, axis in zip(axes, spec.axes):
        labelled = [False]
        levels = [p.values[axis] for p in spec.points]
        categories = None if _numeric(levels) else sorted(set(map(str, levels)))
        for controller, own in _by_controller(rows, metric).items():
            values = [by_point[r["point"]].values[axis] for r in own]
            x = values if categories is None else [categories.index(str(v)) for v in values]
            ax.plot(x, [np.nan if r[metric] is None else r[metric] for r in own], "o", ms=4, alpha=0.7,
                    label=label(controller))
            _mark_saturated(ax, x, own, metric, labelled=labelled)
        if _log_scale(levels):
            ax.set_xscale("log")
        if categories is not None:
            ax.set_xticks(range(len(categories)), categories)
        ax.set_yscale("log")
        for log_axis in (ax.xaxis, ax.yaxis):
            if log_axis.get_scale() == "log":  # a grid line per decade: matplotlib's minor ticks
                log_axis.set_minor_locator(NullLocator())  # cost more to draw than the panel
        ax.set_xlabel(_axis_label(spec, axis), fontsize=8)
        ax.set_ylabel(title, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"{spec.name}: {title} at every point", fontsize=10)
    width = 4.6 * len(spec.axes)  # fixed margins in inches (tight_layout costs 0.45 s a figure)
    fig.subplots_adjust(left=0.75 / width, right=1 - 0.15 / width, bottom=0.13, top=0.88, wspace=0.3)
    return fig


def sweep_figures(spec, rows: list[dict]) -> dict[str, Figure]:
    """File stem -> figure, one per metric of :data:`PLOTTED` (rows as :func:`sweep_rows` gives)."""
    shape = spec.grid_shape
    if shape is not None and len(shape) == 1:
        draw = _line_figure
    elif shape is not None and len(shape) == 2:
        draw = _heat_figure
    else:
        draw = _scatter_figure
    return {stem: draw(spec, rows, metric, title) for metric, (stem, title) in PLOTTED.items()}
