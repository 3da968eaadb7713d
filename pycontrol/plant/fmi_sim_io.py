"""Commands as input files for CSV-driven FMI importers (fmi-sim), with the plant's
sample-and-hold semantics (:mod:`pycontrol.plant.result`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pycontrol.plant.result import INPUTS, check_grid
from pycontrol.plant.table import write_number_csv


def write_held_input_csv(path: str | Path, u, *, t) -> Path:
    """Write commands as an input CSV (``time,u1,u2``) that CSV-driven FMI importers
    interpolating linearly between rows (fmi-sim does) read as the same sample and hold.

    Every hold boundary ``t[k]`` gets two rows, ``(t[k], u[k-1])`` then ``(t[k], u[k])``:
    between rows of equal value linear interpolation is constant, and a repeated time is
    an input event where the value switches. The last command ``u[-1]`` acts at ``t[-1]``
    only, so it is not written (the file ends on ``(t[-1], u[-2])``).

    Parameters
    ----------
    path : file to write.
    u : (N, 2) [rad], ``u[k]`` held over ``[t[k], t[k+1])``.
    t : (N,) [s], strictly increasing.
    """
    u, t = check_grid(u, t)
    times = np.repeat(t, 2)[1:-1]
    values = np.repeat(u[:-1], 2, axis=0)
    return write_number_csv(path, {"time": times, **{name: values[:, j] for j, name in enumerate(INPUTS)}})
