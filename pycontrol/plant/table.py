"""Tabular results: a NumPy structured array with ``write_csv`` and, when pandas is
installed, ``to_dataframe`` (the shape of fmpy's results: a ``time`` column, then one
column per variable); [`write_number_csv`][pycontrol.plant.table.write_number_csv], the
project's CSV of numbers (run CSVs, plant results, trajectories)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

#: Rows formatted by one ``%`` operation in ``write_number_csv``.
CSV_CHUNK_ROWS = 2048


def write_number_csv(path: str | Path, columns: Mapping[str, Any]) -> Path:
    """Write equally long columns of numbers as CSV: the names on the header line, then one
    line per row, every number as ``%.17g`` (it reads back exactly), comma-separated.

    The text is byte for byte what ``numpy.savetxt(path, np.column_stack(values),
    delimiter=",", header=",".join(names), comments="", fmt="%.17g")`` writes, in three
    quarters of its time: a chunk of rows is formatted by one ``%`` of a repeated row
    template (``numpy.savetxt`` formats and writes each row by itself; what is left is
    the formatting of the numbers).

    Parameters
    ----------
    path : str or Path
        The file to write.
    columns : Mapping
        Header name (e.g. ``"t[s]"``) to its (N,) values, in file order.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    table = np.column_stack([np.asarray(v, dtype=float) for v in columns.values()])
    row = ",".join(["%.17g"] * table.shape[1]) + "\n"
    with path.open("w", encoding="utf-8") as f:  # text mode, as numpy.savetxt: a platform's own line ends
        f.write(",".join(columns) + "\n")
        for start in range(0, len(table), CSV_CHUNK_ROWS):
            chunk = table[start:start + CSV_CHUNK_ROWS]
            f.write((row * len(chunk)) % tuple(chunk.ravel().tolist()))
    return path


class ResultTable:
    """A structured array (``array``: one field per column, ``time`` first) and its views.

    ``table["q1"]`` is a column; ``table.names`` the column names.
    """

    def __init__(self, array: np.ndarray):
        if array.dtype.names is None:
            raise TypeError("a ResultTable holds a NumPy structured array")
        self.array = array

    @classmethod
    def from_columns(cls, columns: dict[str, Any]) -> "ResultTable":
        """A table of equally long 1-D columns (name -> values), in that order."""
        values = [np.asarray(v, dtype=float) for v in columns.values()]
        array: np.ndarray = np.empty(values[0].shape[0] if values else 0, dtype=[(name, float) for name in columns])
        for name, value in zip(columns, values):
            array[name] = value
        return cls(array)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.array.dtype.names or ())

    def __getitem__(self, name: str) -> np.ndarray:
        return self.array[name]

    def __len__(self) -> int:
        return len(self.array)

    def as_array(self) -> np.ndarray:
        """The structured array itself."""
        return self.array

    def write_csv(self, file: str | Path | IO[str], units: Mapping[str, str | None] | None = None) -> None:
        """Write the table as CSV, every number with ``repr`` (it reads back exactly).

        Parameters
        ----------
        file : str, Path or file
            Where to write.
        units : Mapping or None
            Column name to unit: the header is the project's (``t[s]``, then
            ``name[unit]``, as run CSVs and logs). None: fmpy's ``write_csv`` header
            (quoted names, ``time``).
        """
        if units is None:
            header = [f'"{name}"' for name in self.names]
        else:
            header = ["t[s]" if name == "time" else f"{name}[{units[name]}]" if units.get(name) else name
                      for name in self.names]
        lines = [",".join(header)]
        columns = [self.array[name] for name in self.names]
        for i in range(len(self.array)):
            lines.append(",".join(repr(c[i].item()) for c in columns))
        text = "\n".join(lines) + "\n"
        if isinstance(file, (str, Path)):
            Path(file).write_text(text)
        else:
            file.write(text)

    def to_dataframe(self) -> Any:
        """The table as a :class:`pandas.DataFrame` (needs pandas, which pycontrol does not
        require: without it use :meth:`as_array`)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("to_dataframe() needs pandas (pip install pandas); as_array() gives the same "
                              "columns as a NumPy structured array") from None
        return pd.DataFrame.from_records(self.array)
