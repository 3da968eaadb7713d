"""An FMU simulated by fmpy as ``fmpy simulate`` does (``pycontrol simulate``,
``pycontrol.simulate``): ``fmpy.simulate_fmu`` with an input CSV and start values, its
result as a [ResultTable][pycontrol.plant.table.ResultTable].

CSV convention (run CSVs, logs, ``simulate``'s input and output): a header of
``name[unit]`` in the FMU's declared units, time first as ``t[s]``; fmpy's own format
(``time``, names without units) is read too.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pycontrol.errors import ContourError, did_you_mean
from pycontrol.plant.table import ResultTable

#: The headers a time column may have: the project's and fmpy's.
TIME_HEADERS = ("t[s]", "time")


def split_header(header: str) -> tuple[str, str | None]:
    """``"u1[rad]"`` -> ``("u1", "rad")``; ``"u1"`` -> ``("u1", None)``."""
    header = header.strip().strip('"')
    if header.endswith("]") and "[" in header:
        name, _, unit = header[:-1].partition("[")
        return name.strip(), unit.strip()
    return header, None


def fmu_units(fmu: str | Path, causality: str | None = None) -> dict[str, str | None]:
    """The FMU's variables (of ``causality``, e.g. ``"input"``; default all) and their
    declared units, in the model description's order.

    Parameters
    ----------
    fmu : str or Path
        The FMU file.
    causality : str or None
        Only the variables of this causality.

    Returns
    -------
    dict
        Variable name to its unit (None: none declared).
    """
    from fmpy import read_model_description

    out = {}
    for v in read_model_description(str(fmu)).modelVariables:
        if causality is None or v.causality == causality:
            out[v.name] = v.unit or (v.declaredType.unit if v.declaredType is not None else None)
    return out


def state_outputs(fmu: str | Path) -> list[str]:
    """The FMU's outputs that do not depend on an input directly (its model structure's
    dependencies): the angles, velocities and tool position of the plant, not its
    acceleration and torque. Those are sampled by fmpy after each step under the command
    of the step before, so a row of them would not go with its own command (a log's
    convention); name them in ``output`` to record them all the same.

    Parameters
    ----------
    fmu : str or Path
        The FMU file.

    Returns
    -------
    list of str
        The outputs' names, in the model description's order.
    """
    from fmpy import read_model_description

    description = read_model_description(str(fmu))
    inputs = {v.name for v in description.modelVariables if v.causality == "input"}
    return [o.variable.name for o in description.outputs
            if o.dependencies is None or not inputs & {d.name for d in o.dependencies}]


def read_input_csv(path: str | Path, inputs: Mapping[str, str | None]) -> tuple[np.ndarray, list[str]]:
    """An input CSV mapped onto an FMU's inputs: time first (``t[s]`` or ``time``), then a
    column per input, named ``u1[rad]`` (the FMU's unit) or ``u1``.

    Columns that are not the FMU's inputs (a run CSV's angles, errors, ...) are left out and
    listed; an input without a column, a column in another unit, or a bad time column is an
    error naming the header expected and the nearest one found.

    Parameters
    ----------
    path : str or Path
        The CSV file.
    inputs : Mapping
        The FMU's input names to their units ([fmu_units][pycontrol.plant.fmpy_run.fmu_units]).

    Returns
    -------
    tuple
        (the structured array fmpy takes: ``time``, then the inputs; the headers left out).

    Raises
    ------
    ContourError
        Every problem of the file, in one message.
    """
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as file:
            headers = next(csv.reader(file), [])
        values = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError, StopIteration) as exc:
        raise ContourError(f"input CSV {path}: {exc}") from None
    headers = [h.strip().strip('"') for h in headers]
    if not headers or values.shape[1] != len(headers):
        raise ContourError(f"input CSV {path}: {len(headers)} headers but {values.shape[1]} columns of numbers")
    problems = []
    if headers[0] not in TIME_HEADERS:
        problems.append(f"first column {headers[0]!r}: expected the time, headed {' or '.join(TIME_HEADERS)}")
    found: dict[str, int] = {}
    for k, header in enumerate(headers[1:], 1):
        name, unit = split_header(header)
        if name not in inputs:
            continue
        if unit is not None and inputs[name] is not None and unit != inputs[name]:
            problems.append(f"column {header!r}: unit {unit!r}, the FMU's input {name} is in {inputs[name]!r} "
                            f"(head it {name}[{inputs[name]}])")
        found[name] = k
    for name, unit in inputs.items():
        if name not in found:
            expected = f"{name}[{unit}]" if unit else name
            problems.append(f"no column for the FMU's input {name} (expected {expected!r} or {name!r})"
                            f"{did_you_mean(name, [split_header(h)[0] for h in headers[1:]])}")
    if problems:
        raise ContourError(f"input CSV {path}: " + "; ".join(problems)
                           + f"; its headers: {', '.join(headers)}")
    array: np.ndarray = np.empty(len(values), dtype=[("time", float)] + [(name, float) for name in inputs])
    array["time"] = values[:, 0]
    for name, k in found.items():
        array[name] = values[:, k]
    left_out = [h for k, h in enumerate(headers[1:], 1) if k not in found.values()]
    return array, left_out


def simulate_fmu(fmu: str | Path, *, input: str | Path | np.ndarray | None = None,
                 start_values: Mapping[str, Any] | None = None, start_time: float | None = None,
                 stop_time: float | None = None, step_size: float | None = None,
                 output_interval: float | None = None, relative_tolerance: float | None = None,
                 solver: str = "CVode", output: Sequence[str] | None = None,
                 fmi_type: str | None = None, log: Callable[[str], None] | None = None) -> ResultTable:
    """Simulate ``fmu`` with ``fmpy.simulate_fmu``; the same arguments, fmpy's defaults
    (the FMU's default experiment), and the result as a table.

    Parameters
    ----------
    fmu : str or Path
        The FMU file.
    input : str, Path, numpy.ndarray or None
        An input CSV file ([read_input_csv][pycontrol.plant.fmpy_run.read_input_csv]) or a
        structured array (``time`` then inputs).
    start_values : Mapping or None
        Variable name to start value (parameters, start states).
    start_time, stop_time, step_size, output_interval, relative_tolerance, solver : float or str
        As ``fmpy.simulate_fmu`` (None: the FMU's default experiment).
    output : Sequence of str or None
        The variables to record (default: the FMU's inputs, then its outputs that do not
        depend on the inputs directly, [state_outputs][pycontrol.plant.fmpy_run.state_outputs],
        so the result reads as a log). An input's column holds the value applied from the
        row's time on, as a log's command column (fmpy's recorder reads the inputs before
        the next step sets them: one row late).
    fmi_type : str or None
        ``"ModelExchange"`` or ``"CoSimulation"`` (default: fmpy's choice).
    log : callable or None
        Takes a note line (the input CSV's columns left out).
    """
    from fmpy import simulate_fmu as fmpy_simulate

    signals: np.ndarray | None
    if isinstance(input, (str, Path)):
        signals, left_out = read_input_csv(input, fmu_units(fmu, "input"))
        if left_out and log:
            log(f"{input}: columns not inputs of the FMU, left out: {', '.join(left_out)}")
    else:
        signals = input
    if not output:
        output = [*fmu_units(fmu, "input"), *state_outputs(fmu)]
    result = fmpy_simulate(str(fmu), start_time=start_time, stop_time=stop_time, step_size=step_size,
                           output_interval=output_interval, relative_tolerance=relative_tolerance, solver=solver,
                           start_values=dict(start_values or {}), input=signals, output=list(output),
                           fmi_type=fmi_type)
    result = np.array(result)
    if signals is not None:  # each row's inputs as applied from its time on (see the docstring)
        for name in (signals.dtype.names or ())[1:]:
            if name in result.dtype.names:
                result[name] = np.interp(result["time"], signals["time"], signals[name])
    return ResultTable(result)
