"""The data shipped inside the package: the Modelica source of the plant and the scenario
files (with their data). Found through :mod:`importlib.resources`, so they are where the
package is, in a source checkout as in an installed wheel (the repository's top-level
``modelica`` and ``scenarios`` are links to these folders).
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from pycontrol.errors import ContourError


class ResourceError(ContourError):
    """Package data is missing or a shipped scenario name is unknown."""


def _data(name: str) -> Path:
    root = files("pycontrol") / "data" / name
    # pymoca and the C compiler need real files: the package must be installed unzipped
    # (pip always installs wheels so).
    if not isinstance(root, Path) or not root.is_dir():
        raise ResourceError(f"package data folder pycontrol/data/{name} is missing from the installed "
                            f"package ({root}); reinstall pycontrol")
    return root


def modelica_dir() -> Path:
    """Root of the Modelica package tree ``ContourArm`` (the plant's source)."""
    return _data("modelica")


def scenario_dir() -> Path:
    """Folder of the shipped scenario files (``*.toml``, data files in ``data/``)."""
    return _data("scenarios")


def template_dir() -> Path:
    """Folder of the Jinja2 templates of the report pages (``run.html``, ``sweep.html``)."""
    return _data("templates")


def shipped_scenarios() -> dict[str, Path]:
    """Shipped scenario name (file stem) -> file, sorted by name."""
    return {p.stem: p for p in sorted(scenario_dir().glob("*.toml"))}


def scenario_file(name_or_path: str | Path) -> Path:
    """A scenario file given by path, or by the name of a shipped scenario.

    An existing file wins; otherwise ``name_or_path`` (with or without ``.toml``) must be a
    shipped scenario's name. Raises :class:`ResourceError` naming the shipped ones.
    """
    path = Path(name_or_path)
    if path.is_file():
        return path
    shipped = shipped_scenarios()
    name = path.name.removesuffix(".toml")
    if path.parent == Path(".") and name in shipped:
        return shipped[name]
    raise ResourceError(f"{name_or_path}: no such scenario file, nor a shipped scenario "
                        f"(shipped: {', '.join(shipped)}; `pycontrol scenarios` lists them)")
