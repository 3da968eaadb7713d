"""``DIR/index.html``: one static page that shows a run or a sweep at a glance.

A run's page has the metrics table (every controller of ``summary.json``, failed ones with
their error), the pictures the run wrote, where the learned controllers stand against
their training envelope (coverage) and the training records. A sweep's page has the
plots and the table of ``sweep.csv``. Tables sort when a header is clicked. The page
needs no server and loads nothing from the network: the pictures are the PNG files beside
it, linked relatively, so the folder can be moved or zipped whole.

The HTML comes from the Jinja2 templates in ``pycontrol/data/templates`` (escaping on).
"""

from __future__ import annotations

import datetime
import importlib.metadata
import json
from pathlib import Path

import jinja2

from pycontrol.experiment import registry
from pycontrol.resources import template_dir

#: Run-page metric columns: summary key -> (header, unit).
RUN_COLUMNS = {"e_rms_cart_mm": ("Cartesian E_rms", "mm"), "contour_err_max_mm": ("largest contour error", "mm"),
               "e_rms_joint_rad": ("joint E_rms", "rad"), "tau_ratio_max": ("largest |tau| / tau_max", "")}
#: The run's pictures, in page order, with their captions.
RUN_PICTURES = {"contour.png": "Objective and actual contours, deviation magnified",
                "error.png": "Contour error over time",
                "torque.png": "Motor torque against its limit",
                "coverage.png": "The default learned controller's error and its distance to the training envelope"}


def _environment() -> jinja2.Environment:
    return jinja2.Environment(loader=jinja2.FileSystemLoader(template_dir()),
                              autoescape=True, undefined=jinja2.StrictUndefined, keep_trailing_newline=True)


def _number(value) -> str:
    """A metric as shown: four significant digits, or empty for a missing one."""
    return "" if value is None else f"{value:.4g}" if isinstance(value, float) else str(value)


def _shown(value) -> str:
    """A table cell: a number as :func:`_number` shows it, a list as JSON (as ``sweep.csv``)."""
    return json.dumps(value) if isinstance(value, list) else _number(value)


def _flat(record, prefix: str = "") -> list[tuple[str, str]]:
    """A nested training record as (dotted key, value) rows, lists indexed."""
    if isinstance(record, dict):
        return [row for key, value in record.items() for row in _flat(value, f"{prefix}{key}.")]
    if isinstance(record, list) and any(isinstance(v, (dict, list)) for v in record):
        return [row for i, value in enumerate(record) for row in _flat(value, f"{prefix}{i}.")]
    return [(prefix.rstrip("."), _shown(record))]


def _stamp() -> str:
    when = datetime.datetime.now().astimezone()
    return f"pycontrol {importlib.metadata.version('pycontrol')}, {when:%Y-%m-%d %H:%M %Z}"


def run_page(summary: dict, pictures: list[str]) -> str:
    """The HTML of a run's page from its ``summary.json`` contents and the file names of
    the pictures the run drew beside it, ``pictures`` (shown in ``RUN_PICTURES`` order)."""
    rows = []
    for name, result in summary["controllers"].items():
        coverage = result.get("coverage") or {}
        rows.append({"name": name, "label": result.get("label", registry.label(name)),
                     "error": result.get("error"), "saturated": result.get("saturated"),
                     "values": [(result.get(key), _number(result.get(key))) for key in RUN_COLUMNS],
                     "inside": coverage.get("inside"), "worst": coverage.get("worst", "")})
    pictures = [(file, caption) for file, caption in RUN_PICTURES.items() if file in pictures]
    training = {name: [_flat(record) for record in rounds] for name, rounds in summary["training"].items()}
    settings = [(key, _number(summary[key])) for key in ("path", "law", "duration_s", "hold_s", "tau_max")]
    from pycontrol.experiment.describe import source_text

    sources = [(label, source_text(summary[key])) for key, label in (("plant", "plant"),
                                                                     ("nominal", "controllers' model"))
               if summary.get(key)]
    parameters = sorted((summary.get("plant") or {}).get("parameters", {}).items())
    values = dict(parameters)
    friction = [f"{k} = {_number(values[k])}" for k in ("D1", "D2", "mu1", "mu2") if k in values]
    if friction:  # the header says what arm ran, its friction first (the rest below)
        sources.append(("plant friction", ", ".join(friction)))
    return _environment().get_template("run.html").render(
        summary=summary, settings=settings + sources, columns=RUN_COLUMNS, rows=rows, pictures=pictures,
        training=training, notes=summary.get("notes", []), parameters=[(k, _number(v)) for k, v in parameters],
        stamp=_stamp())


def sweep_page(spec, columns: list[str], rows: list[dict], pictures: list[str], *, failed: list[str]) -> str:
    """The HTML of a sweep's page: its plots (file names beside the page) and its table
    (the ``columns`` and ``rows`` of ``sweep.csv``)."""
    table = [[(row.get(c), _shown(row.get(c))) for c in columns] for row in rows]
    return _environment().get_template("sweep.html").render(
        spec=spec, columns=columns, table=table, pictures=pictures, failed=failed, stamp=_stamp())


def write_run_page(summary: dict, folder: str | Path, pictures: list[str]) -> Path:
    """Write ``folder/index.html`` for a run that drew ``pictures`` (file names in
    ``folder``); returns its path."""
    path = Path(folder) / "index.html"
    path.write_text(run_page(summary, pictures), encoding="utf-8")
    return path


def write_sweep_page(spec, columns: list[str], rows: list[dict], folder: str | Path, *, failed: list[str]) -> Path:
    """Write ``folder/index.html`` for a sweep, showing every PNG beside it; returns its path."""
    folder = Path(folder)
    pictures = sorted(p.name for p in folder.glob("*.png"))
    path = folder / "index.html"
    path.write_text(sweep_page(spec, columns, rows, pictures, failed=failed), encoding="utf-8")
    return path
