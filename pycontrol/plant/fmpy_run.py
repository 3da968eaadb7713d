"""An FMU simulated by fmpy as ``fmpy simulate`` does (``pycontrol simulate``,
:func:`pycontrol.simulate`): :func:`fmpy.simulate_fmu` with an input CSV in fmpy's format
and start values, its result as a :class:`~pycontrol.plant.table.ResultTable`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pycontrol.plant.table import ResultTable


def read_input_csv(path: str | Path) -> np.ndarray:
    """An input CSV (a ``time`` column, then inputs by name) as fmpy reads it
    (:func:`fmpy.util.read_csv`)."""
    from fmpy.util import read_csv

    return read_csv(str(path))


def simulate_fmu(fmu: str | Path, *, input: str | Path | np.ndarray | None = None,
                 start_values: Mapping[str, Any] | None = None, start_time: float | None = None,
                 stop_time: float | None = None, step_size: float | None = None,
                 output_interval: float | None = None, relative_tolerance: float | None = None,
                 solver: str = "CVode", output: Sequence[str] | None = None,
                 fmi_type: str | None = None) -> ResultTable:
    """Simulate ``fmu`` with :func:`fmpy.simulate_fmu`; the same arguments, fmpy's defaults
    (the FMU's default experiment), and the result as a table.

    Parameters
    ----------
    fmu : the FMU file.
    input : an input CSV file (fmpy's format) or a structured array (``time`` then inputs).
    start_values : variable name -> start value (parameters, start states).
    start_time, stop_time, step_size, output_interval, relative_tolerance, solver :
        as :func:`fmpy.simulate_fmu` (None: the FMU's default experiment).
    output : the variables to record (default: fmpy's, the outputs).
    fmi_type : ``"ModelExchange"`` or ``"CoSimulation"`` (default: fmpy's choice).
    """
    from fmpy import simulate_fmu as fmpy_simulate

    signals = read_input_csv(input) if isinstance(input, (str, Path)) else input
    result = fmpy_simulate(str(fmu), start_time=start_time, stop_time=stop_time, step_size=step_size,
                           output_interval=output_interval, relative_tolerance=relative_tolerance, solver=solver,
                           start_values=dict(start_values or {}), input=signals,
                           output=list(output) if output else None, fmi_type=fmi_type)
    return ResultTable(np.asarray(result))
