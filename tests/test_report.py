"""The run's pictures (``pycontrol.experiment.report``): a time series is drawn through the
samples that set its pixels, at most four per pixel column, and the picture is the one
drawn through every sample."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from pycontrol.experiment import report
from pycontrol.experiment.report import pixel_column_extremes


def test_each_pixel_column_keeps_its_first_lowest_highest_and_last_sample():
    """By hand: column 0 holds samples 0-4, column 1 samples 5-7, column 2 sample 8."""
    px = [0.1, 0.3, 0.5, 0.7, 0.9, 1.2, 1.4, 1.6, 2.5]
    y = [5, 1, 9, 3, 4, 2, 2, 8, 7]
    # column 0: first 0, lowest 1 (1), highest 2 (9), last 4; sample 3 (3) lies between them.
    # column 1: first 5 is the lowest too (2, before sample 6's equal 2), 7 the highest and last.
    assert pixel_column_extremes(px, y).tolist() == [0, 1, 2, 4, 5, 7, 8]
    # a NaN breaks the line: it stays, with its neighbours; the extremes are of the numbers
    assert pixel_column_extremes(np.arange(8) / 10, [3, 1, 4, np.nan, 5, 9, 2, 6]).tolist() == [0, 1, 2, 3, 4, 5, 7]
    assert pixel_column_extremes([], []).tolist() == []


def test_the_kept_samples_are_those_a_loop_over_the_columns_finds():
    """Oracle: a Python loop over the runs of consecutive samples in one column (the first,
    the last, the first lowest, the first highest), on random lines with ties, their pixel
    places in order and not."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(1, 60))
        px = rng.uniform(0.0, rng.uniform(1.0, 12.0), n)
        if rng.random() < 0.5:
            px.sort()
        y = rng.integers(0, 4, n).astype(float)
        expected, start = set(), 0
        for k in range(1, n + 1):
            if k == n or np.floor(px[k]) != np.floor(px[start]):
                run = range(start, k)
                expected |= {start, k - 1, min(run, key=lambda i: (y[i], i)), max(run, key=lambda i: (y[i], -i))}
                start = k
        assert pixel_column_extremes(px, y).tolist() == sorted(expected)


def _figures() -> dict:
    """The time series pictures of a run-like 10 s at 1 ms: smooth signals, contour errors
    with dips over decades, a torque at its limit, one sample's spike and one's dip."""
    t = np.linspace(0.0, 10.0, 10001)
    errors = {f"c{i}": np.abs(np.sin((1 + i) * t + i)) * 10.0 ** -i + 1e-6 for i in range(4)}
    errors["c0"][5003] = 30.0
    tau = np.column_stack([np.clip(2.5 * np.sin(3 * t), -2.0, 2.0), 0.5 * np.sin(7 * t) * np.cos(0.5 * t)])
    tau[7001, 1] = -0.99
    distance = np.maximum(0.0, np.sin(t)) * 1.5
    gate = np.column_stack([np.clip(1 - distance, 0, 1), np.clip(1 - 2 * distance, 0, 1)])
    return {"error": lambda: report.error_figure(t, errors, title="error"),
            "torque": lambda: report.torque_figure(t, {"a": tau, "b": -0.8 * tau}, (2.0, 1.0), planned=(1.8, 0.9)),
            "coverage": lambda: report.coverage_figure(t, {k: errors[k] for k in ("c0", "c1")}, distance, gate=gate,
                                                       margin=0.5, title="coverage")}


def _pixels(fig) -> np.ndarray:
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].astype(int)


def _points(fig) -> int:
    return sum(len(line.get_xdata()) for ax in fig.axes for line in ax.get_lines())


#: Pixels that may differ by more than a quarter of the intensity range, per picture: the
#: antialiasing of steep strokes (measured 1.0e-3, 0, 2.3e-4). Every 5th sample drawn
#: instead differs in 8.5e-3, 6.4e-4, 1.1e-3 (the spike and the dip lost), each column's
#: first and last alone in 9.7e-3, 2.9e-4, 2.1e-3.
TOLERANCE = {"error": 2e-3, "torque": 1e-4, "coverage": 5e-4}


@pytest.mark.parametrize("picture", list(TOLERANCE))
def test_a_time_series_picture_is_the_one_drawn_through_every_sample(picture, monkeypatch):
    """Oracle: the same figure with every sample drawn (the reduction turned off), its
    legend placed by matplotlib among all of them. The reduced one draws at most a sixth
    of the points."""
    make = _figures()[picture]
    reduced = make()
    monkeypatch.setattr(report, "fit_to_pixels", lambda fig, best=(): fig)
    full = make()
    assert _points(reduced) < _points(full) / 6, (_points(reduced), _points(full))
    differ = (np.abs(_pixels(reduced) - _pixels(full)).max(axis=2) > 64).mean()
    assert differ <= TOLERANCE[picture], f"{picture}: {differ:.1e} of the pixels differ"


def test_a_best_legend_sits_where_every_sample_puts_it(monkeypatch):
    """The top line wiggles over its right half: four samples a pixel column kept there, two
    on its smooth left half, and the other lines smooth. Counted by the kept samples,
    matplotlib's ``loc="best"`` would move the legend from the upper right to the lower
    right. Oracle: its place among all the samples."""
    t = np.linspace(0.0, 10.0, 10001)
    smooth = 1 + 0.02 * np.sin(t)
    errors = {"top": 0.1 * np.where(t < 5, 1.0, 1 + 0.05 * (-1.0) ** np.arange(t.size)), "middle": 1e-4 * smooth,
              "low": 1e-7 * smooth}

    def legend_box(fig) -> tuple:
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        return fig.axes[0].get_legend().get_window_extent(canvas.get_renderer()).bounds

    reduced = legend_box(report.error_figure(t, errors))
    monkeypatch.setattr(report, "fit_to_pixels", lambda fig, best=(): fig)
    assert reduced == pytest.approx(legend_box(report.error_figure(t, errors)))
