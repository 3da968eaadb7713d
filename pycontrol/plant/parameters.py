"""The plant FMU's parameters as its modelDescription declares them (names, start values,
bounds, units), for checking parameter values before a run."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from pycontrol.errors import PlantError
from pycontrol.plant.fmu_cache import default_fmu
from pycontrol.plant.fmu_driver import Fmu


@dataclass(frozen=True)
class ParameterInfo:
    """A parameter as the FMU's modelDescription declares it.

    ``min`` and ``max`` are the declared bounds (infinite when not declared); a description
    ending in ``(> 0)`` marks a parameter that must be strictly positive, the convention of
    the Modelica source, which the FMU enforces at initialization.
    """

    name: str
    start: float
    min: float
    max: float
    unit: str
    description: str

    @property
    def positive(self) -> bool:
        return "(> 0)" in self.description

    def problem(self, value: float) -> str | None:
        """What is wrong with ``value`` for this parameter (None when it is acceptable)."""
        if not math.isfinite(value):
            return f"expected a finite number ({self.description})"
        if self.positive and not value > 0:
            return f"expected a number > 0 ({self.description})"
        if value < self.min:
            return f"expected a number >= {self.min:g} ({self.description})"
        if value > self.max:
            return f"expected a number <= {self.max:g} ({self.description})"
        return None


@lru_cache(maxsize=16)
def _parameter_info(path: str, stamp: tuple) -> dict[str, ParameterInfo]:
    from fmpy import read_model_description

    try:
        description = read_model_description(path)
    except Exception as exc:  # fmpy raises bare Exceptions on bad archives
        raise PlantError(f"{path}: not a readable FMU: {exc}") from exc

    def bound(value, default):
        return default if value in (None, "") else float(value)

    out = {}
    for v in description.modelVariables:
        if v.causality != "parameter":
            continue
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None else "") or ""
        out[v.name] = ParameterInfo(name=v.name, start=float(v.start), min=bound(v.min, -math.inf),
                                    max=bound(v.max, math.inf), unit=unit, description=v.description or "")
    return out


def parameter_info(fmu=None) -> dict[str, ParameterInfo]:
    """Name -> :class:`ParameterInfo` of every parameter an FMU's modelDescription declares.

    Parameters
    ----------
    fmu : an open :class:`Fmu`, an FMU path, or None for :func:`default_fmu`.
    """
    path = fmu.path if isinstance(fmu, Fmu) else (default_fmu() if fmu is None else Path(fmu))
    try:
        stat = path.stat()
    except OSError as exc:
        raise PlantError(f"{path}: no such FMU file ({exc.strerror})") from None
    return dict(_parameter_info(str(path), (stat.st_mtime_ns, stat.st_size)))


def package_parameter_info(package) -> dict[str, ParameterInfo]:
    """Name -> [ParameterInfo][pycontrol.plant.parameters.ParameterInfo] of every
    parameter a Modelica package's top model declares: what its FMU will declare, without
    building it (read by pymoca, as the FMU's build reads them).

    Flattening the package takes pymoca about a second, on every validation of a scenario;
    the result is a cache entry (kind ``parameter_info``, [`current`][pycontrol.cache.current])
    keyed by the package's content, pymoca's version and the source of the modules that
    read it, so a package changed in any file, or a changed reader, is read again.

    Parameters
    ----------
    package : ModelicaPackage
        The package; its top model is checked against the FMU contract.

    Raises
    ------
    ModelError
        The package does not translate or breaks the contract (file and line).
    """
    import hashlib

    import pymoca

    from pycontrol.cache import current, digest

    readers = [Path(__file__).with_name(name) for name in ("modelica.py", "package.py", "parameters.py")]
    key = digest({"package": package.digest, "pymoca": pymoca.__version__,
                  "readers": [hashlib.sha256(path.read_bytes()).hexdigest() for path in readers]})
    cache = current()
    stored = cache.get_json("parameter_info", key)
    if stored is not None:
        return {name: ParameterInfo(**{**fields, "min": -math.inf if fields["min"] is None else fields["min"],
                                       "max": math.inf if fields["max"] is None else fields["max"]})
                for name, fields in stored.items()}
    info = {v.name: ParameterInfo(name=v.name, start=v.start, min=v.min, max=v.max, unit=v.unit,
                                  description=v.description)
            for v in package.explicit_model().parameters}
    cache.put_json("parameter_info", key, {
        name: {"name": p.name, "start": p.start, "min": p.min if math.isfinite(p.min) else None,
               "max": p.max if math.isfinite(p.max) else None, "unit": p.unit, "description": p.description}
        for name, p in info.items()}, record={"package": package.record()})
    return info
