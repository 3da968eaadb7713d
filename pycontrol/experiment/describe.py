"""What a file is and what is in it (``pycontrol info``): an FMU, a Modelica package, a
scenario, a saved artifact (any kind :func:`pycontrol.control.artifacts.load_artifact`
reads), a run's folder, a cache folder. Each is a dict (:func:`describe`) and readable
text (:func:`text`)."""

from __future__ import annotations

import json
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def size_text(size: int) -> str:
    """``12.3 MB`` for a byte count."""
    value = float(size)
    for unit in ("B", "kB", "MB", "GB"):
        if value < 1000 or unit == "GB":
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1000
    return f"{size} B"  # pragma: no cover


def record_text(record: Mapping[str, Any], width: int = 100) -> str:
    """A cache entry's record (what it was made from), on one line, shortened."""
    line = ", ".join(f"{k}={_short(v)}" for k, v in record.items())
    return line if len(line) <= width else line[:width - 3] + "..."


def _short(value: Any) -> str:
    if isinstance(value, (dict, list)):
        text = json.dumps(value, sort_keys=True)
        return text if len(text) <= 40 else text[:37] + "..."
    return str(value)


def _abridged(value: Any, items: int = 6) -> Any:
    """JSON ``value`` with long lists shortened (``[a, b, ... (N items)]``), for reading."""
    if isinstance(value, dict):
        return {k: _abridged(v, items) for k, v in value.items()}
    if isinstance(value, list):
        if len(value) > items:
            return [_abridged(v, items) for v in value[:3]] + [f"... ({len(value)} items)"]
        return [_abridged(v, items) for v in value]
    return value


def kind_of(path: str | Path) -> str:
    """``"fmu"``, ``"modelica"``, ``"run"``, ``"cache"``, ``"artifact"`` or ``"scenario"``
    (a shipped name too)."""
    p = Path(path)
    if p.is_dir():
        for marker, kind in (("modelDescription.xml", "fmu"), ("package.mo", "modelica"), ("summary.json", "run")):
            if (p / marker).is_file():
                return kind
        return "cache"
    if p.suffix.lower() == ".fmu":
        return "fmu"
    if p.suffix.lower() == ".json":
        return "artifact"
    return "scenario"


def fmu_info(path: str | Path) -> dict:
    """An FMU's model, variables (causality, variability, start, unit, min, max), parameters
    and platforms (the ``binaries/`` folders of the archive; ``c-code`` for sources)."""
    from fmpy import read_model_description

    md = read_model_description(str(path))

    def attribute(v, name):
        value = getattr(v, name, None)
        if value is None and v.declaredType is not None:
            value = getattr(v.declaredType, name, None)
        return value

    variables = [{"name": v.name, "causality": v.causality, "variability": v.variability, "type": v.type,
                  "start": v.start, "unit": attribute(v, "unit"), "min": attribute(v, "min"),
                  "max": attribute(v, "max"), "description": v.description} for v in md.modelVariables]
    platforms = []
    if Path(path).is_file():
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
    else:
        names = [str(p.relative_to(path)) for p in Path(path).rglob("*")]
    for name in names:
        parts = name.split("/")
        if len(parts) > 2 and parts[0] == "binaries" and parts[1] not in platforms:
            platforms.append(parts[1])
    if any(n.startswith("sources/") and n.endswith(".c") for n in names):
        platforms.append("c-code")
    interfaces = [name for name, present in (("Model Exchange", md.modelExchange), ("Co-Simulation", md.coSimulation))
                  if present is not None]
    experiment = md.defaultExperiment
    source = None
    if Path(path).is_file():
        from pycontrol.plant.fmu.description import recorded_source

        with zipfile.ZipFile(path) as archive:
            source = recorded_source(archive.read("modelDescription.xml"))
    return {"kind": "FMU", "path": str(path), "source": source, "fmi_version": md.fmiVersion, "model": md.modelName,
            "description": md.description, "generation_tool": md.generationTool, "interfaces": interfaces,
            "platforms": sorted(platforms), "default_experiment": None if experiment is None else {
                "start_time": experiment.startTime, "stop_time": experiment.stopTime,
                "tolerance": experiment.tolerance, "step_size": experiment.stepSize},
            "variables": variables,
            "parameters": [v for v in variables if v["causality"] == "parameter"]}


def package_info(path: str | Path) -> dict:
    """A Modelica package: its top model (checked against the FMU contract), digest,
    inputs, outputs and parameters (unit, default, bounds, description)."""
    from pycontrol.plant.package import ModelicaPackage

    package = ModelicaPackage.at(path, where="PATH")
    model = package.explicit_model()

    def entry(v) -> dict:
        low = "> 0" if v.positive else (f">= {v.min:g}" if v.min > float("-inf") else "")
        high = f"<= {v.max:g}" if v.max < float("inf") else ""
        return {"name": v.name, "unit": v.unit, "default": v.start,
                "bounds": ", ".join(b for b in (low, high) if b) or "any", "description": v.description}

    return {"kind": "Modelica package", "path": str(package.folder), "model": package.class_name,
            "sha256": package.digest, "description": model.description,
            "inputs": [entry(v) for v in model.inputs], "outputs": [entry(v) for v in model.outputs],
            "parameters": [entry(v) for v in model.parameters]}


def run_info(path: str | Path) -> dict:
    """A run's folder (``summary.json``): the scenario, where the plant and the controllers'
    model come from, the plant's parameters, the notes and each controller's E_rms."""
    summary = json.loads((Path(path) / "summary.json").read_text(encoding="utf-8"))
    return {"kind": "run", "path": str(path), "scenario": summary.get("scenario"), "plant": summary.get("plant", {}),
            "nominal": summary.get("nominal", {}), "notes": summary.get("notes", []),
            "controllers": {name: c.get("e_rms_cart_mm", c.get("error"))
                            for name, c in summary.get("controllers", {}).items()}}


def source_text(record: Mapping[str, Any]) -> str:
    """One line for a package record of a run (or an FMU given)."""
    if "fmu" in record:
        recorded = record.get("recorded_source")
        return (f"the FMU {record['fmu']} (sha256 {record['fmu_sha256'][:12]}; "
                + (f"built from {recorded['model']}, sha256 {recorded['sha256'][:12]})" if recorded
                   else "it records no source)"))
    where = "shipped" if record.get("shipped") else record.get("folder", "")
    return f"{record.get('model')} ({where}, sha256 {str(record.get('sha256'))[:12]})"


def scenario_info(path: str | Path, *, overrides: Mapping[str, Any] | None = None, fmu=None) -> dict:
    """A scenario's resolved settings: every key, defaults included (``overrides`` set)."""
    from pycontrol.experiment.overrides import load
    from pycontrol.experiment.scenario import read_toml

    file, document = read_toml(path)
    if "sweep" in document:
        from pycontrol.experiment.overrides import load_sweep

        spec = load_sweep(path, fmu=fmu, overrides=overrides)
        return {"kind": "sweep", "path": str(file), "name": spec.name, "axes": list(spec.axes),
                "points": len(spec.points), "sweep": document["sweep"],
                "settings": spec.points[0].scenario.model_dump(mode="json") if spec.points else {}}
    scenario = load(path, fmu=fmu, overrides=overrides)
    return {"kind": "scenario", "path": str(file), "name": scenario.name,
            "settings": scenario.model_dump(mode="json")}


def artifact_info(path: str | Path) -> dict:
    """What a saved artifact is (kind, format), its shape, and its metadata (what it was
    trained or identified on)."""
    from pycontrol.control.artifacts import load_artifact

    artifact = load_artifact(path)
    data = artifact.to_dict()
    contents = {}
    for key, value in data.items():
        if key in ("format", "metadata"):
            continue
        if isinstance(value, list):
            import numpy as np

            try:
                contents[key] = f"array {tuple(np.shape(value))}"
            except ValueError:
                contents[key] = f"list of {len(value)}"
        elif isinstance(value, dict):
            contents[key] = f"{len(value)} entries" if len(value) > 6 else value
        else:
            contents[key] = value
    info = {"kind": artifact.KIND, "format": artifact.FORMAT, "path": str(path), "class": type(artifact).__name__,
            "contents": contents, "metadata": getattr(artifact, "metadata", {}) or {}}
    from pycontrol.learning.identify import IdentifiedModel

    if isinstance(artifact, IdentifiedModel):  # its values, errors and what was held, not a count
        info["parameters"] = [{"name": n, "value": v, "nominal": artifact.start.get(n),
                               "standard_error": artifact.standard_errors.get(n), "held": artifact.held.get(n)}
                              for n, v in artifact.parameters.items()]
        info["trust"] = list(artifact.trust)
    return info


def _parameter_lines(rows: list[dict]) -> list[str]:
    """An identified model's parameters as a table: value, nominal, standard error, or why
    it was held (parameters the identification did not estimate: nominal and value equal,
    no error, no reason)."""
    lines = [f"  {'parameter':10s} {'value':>12s} {'nominal':>12s} {'std. error':>11s}  estimated?"]
    for r in rows:
        error = r["standard_error"]
        if error is not None:
            status = "yes (base parameter)"
        elif r["held"]:
            status = f"held: {r['held']}"
        else:
            status = "no (taken as known)"
        nominal = "" if r["nominal"] is None else f"{r['nominal']:12.6g}"
        lines.append(f"  {r['name']:10s} {r['value']:12.6g} {nominal:>12s} "
                     f"{'' if error is None else format(error, '11.3g'):>11s}  {status}")
    return lines


def cache_info(cache) -> dict:
    """A cache folder's size and entries per kind (:class:`pycontrol.cache.Cache`)."""
    kinds: dict[str, dict[str, int]] = {}
    for entry in cache.entries():
        k = kinds.setdefault(entry["kind"], {"entries": 0, "bytes": 0})
        k["entries"] += 1
        k["bytes"] += int(entry.get("size") or 0)
    total = sum(p.stat().st_size for p in cache.root.rglob("*") if p.is_file()) if cache.root.is_dir() else 0
    return {"kind": "cache", "path": str(cache.root), "bytes": total,
            "entries": sum(k["entries"] for k in kinds.values()), "kinds": kinds}


def describe(path: str | Path, *, overrides: Mapping[str, Any] | None = None, fmu: Any = None) -> dict:
    """The description of ``path`` (see the module docstring)."""
    kind = kind_of(path)
    if kind == "fmu":
        return fmu_info(path)
    if kind == "cache":
        from pycontrol.cache import Cache

        return cache_info(Cache(path))
    if kind == "artifact":
        return artifact_info(path)
    if kind == "modelica":
        return package_info(path)
    if kind == "run":
        return run_info(path)
    return scenario_info(path, overrides=overrides, fmu=fmu)


def cache_text(cache) -> str:
    """Readable :func:`cache_info`."""
    info = cache_info(cache)
    lines = [f"cache {info['path']}: {size_text(info['bytes'])}, {info['entries']} entries"]
    for kind, k in sorted(info["kinds"].items()):
        lines.append(f"  {kind:12s} {k['entries']:5d} entries  {size_text(k['bytes']):>9s}")
    return "\n".join(lines)


def text(path: str | Path, *, overrides: Mapping[str, Any] | None = None, fmu: Any = None) -> str:
    """Readable :func:`describe` (``fmu``: the plant a scenario is checked against)."""
    info = describe(path, overrides=overrides, fmu=fmu)
    if info["kind"] == "cache":
        from pycontrol.cache import Cache

        return cache_text(Cache(path))
    if info["kind"] == "FMU":
        lines = [f"FMU {info['path']}", f"  FMI version   {info['fmi_version']}", f"  model         {info['model']}",
                 f"  description   {info['description']}", f"  generated by  {info['generation_tool']}",
                 f"  interfaces    {', '.join(info['interfaces'])}", f"  platforms     {', '.join(info['platforms'])}",
                 "  built from    " + (f"{info['source']['model']} (sha256 {info['source']['sha256'][:12]})"
                                       if info["source"] else "(no source recorded)")]
        if info["default_experiment"]:
            lines.append("  default experiment  " + ", ".join(f"{k} {v}" for k, v in info["default_experiment"].items()
                                                           if v is not None))
        lines.append("")
        lines.append(f"  {'name':18s} {'causality':18s} {'variability':12s} {'start':>10s} {'unit':12s} "
                     f"{'min':>8s} {'max':>8s}  description")
        for v in info["variables"]:
            lines.append(f"  {v['name']:18s} {v['causality'] or '':18s} {v['variability'] or '':12s} "
                         f"{v['start'] or '':>10s} {v['unit'] or '':12s} {v['min'] or '':>8s} {v['max'] or '':>8s}  "
                         f"{v['description'] or ''}")
        lines.append(f"  ({len(info['variables'])} variables, {len(info['parameters'])} parameters)")
        return "\n".join(lines)
    if info["kind"] == "Modelica package":
        lines = [f"Modelica package {info['path']}", f"  top model     {info['model']} ({info['description']})",
                 f"  sha256        {info['sha256']}", "  FMU contract  kept (inputs u1, u2; the outputs and parameters "
                 "the toolkit reads, with their units)", ""]
        for group in ("inputs", "outputs", "parameters"):
            lines.append(f"  {group}:")
            lines += [f"    {v['name']:10s} {v['unit'] or '1':8s} {v['default']:>10g}  {v['bounds']:12s} {v['description']}"
                      for v in info[group]]
        return "\n".join(lines)
    if info["kind"] == "run":
        lines = [f"run {info['path']}: scenario {info['scenario']}"]
        if info["plant"]:
            lines.append(f"  plant         {source_text(info['plant'])}")
        if info["nominal"]:
            lines.append(f"  controllers'  {source_text(info['nominal'])}")
        lines += [f"  {note}" for note in info["notes"]]
        lines.append("  E_rms (x, y) [mm]: " + ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}"
                                                         for k, v in info["controllers"].items()))
        if info["plant"].get("parameters"):
            lines.append("  plant parameters: " + ", ".join(f"{k} = {v:g}" for k, v in info["plant"]["parameters"].items()))
        return "\n".join(lines)
    if info["kind"] in ("scenario", "sweep"):
        head = f"{info['kind']} {info['name']} ({info['path']})"
        if info["kind"] == "sweep":
            head += f": {info['points']} points over {', '.join(info['axes'])}; the first point's settings:"
        else:
            head += ": resolved settings (defaults included):"
        return head + "\n" + json.dumps(info["settings"], indent=1, sort_keys=True)
    lines = [f"{info['kind']} ({info['format']}) {info['path']}"]
    lines += [f"  {k}: {json.dumps(v) if isinstance(v, (dict, list)) else v}" for k, v in info["contents"].items()
              if not ("parameters" in info and k in ("parameters", "start", "standard_errors", "held", "trust"))]
    if "parameters" in info:
        lines += _parameter_lines(info["parameters"])
        lines += [f"  trust: {line}" for line in info["trust"]]
    if info["metadata"]:
        lines.append("  trained/identified on (metadata):")
        lines += ["    " + line for line in json.dumps(_abridged(info["metadata"]), indent=1, sort_keys=True).splitlines()]
    else:
        lines.append("  no metadata")
    return "\n".join(lines)
