"""Figures of a plant response (matplotlib, without pyplot)."""

from __future__ import annotations


def plot_result(result, ax=None):
    """Joint angles and torques of a :class:`~pycontrol.plant.result.PlantResult` over time
    (on the two axes ``ax``, or a new figure made without pyplot); returns the matplotlib
    figure."""
    from matplotlib.figure import Figure

    if ax is None:
        fig = Figure(figsize=(7, 5))
        axes = fig.subplots(2, 1, sharex=True)
    else:
        fig, axes = ax[0].figure, ax
    for j in range(2):
        axes[0].plot(result.t, result.q[:, j], label=f"q{j + 1}")
        axes[1].plot(result.t, result.tau[:, j], label=f"tau{j + 1}")
    axes[0].set_ylabel("angle [rad]")
    axes[1].set_ylabel("torque [N.m]")
    axes[1].set_xlabel("t [s]")
    for a in axes:
        a.legend()
    return fig
