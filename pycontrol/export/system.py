"""A scenario's controller and plant as FMUs and an SSP system (``pycontrol export``).

:func:`export_scenario` writes into one folder:

* ``ServoArm.fmu`` (FMI 3.0) and ``ServoArm-fmi2.fmu`` (FMI 2.0): the plant, both built from
  the scenario's plant package (``plant.modelica``; cached, :func:`pycontrol.plant.default_fmu`);
  a plant FMU given as a file is exported as its own FMI version alone, and without an FMI
  2.0 plant there is no ``system.ssp``: every FMU of an export comes from one source;
* ``Controller.fmu`` (FMI 3.0) and ``Controller-fmi2.fmu`` (FMI 2.0): the scenario's objective
  trajectory and one controller (:mod:`pycontrol.export.controller_fmu`), its network from
  the cache, a saved network file the scenario names, or trained;
* ``system.ssp`` (SSP 1.0, :func:`write_system_ssp`): the FMI 2.0 controller into the FMI 2.0
  plant, ``controller.u1 -> plant.u1``, ``controller.u2 -> plant.u2``, the scenario's plant
  parameters and the initial state ``q1_0 q2_0 qd1_0 qd2_0`` (the trajectory's start, as
  :func:`pycontrol.control.drive.drive` sets it) as parameter bindings, and a default
  experiment from 0 to the last hold instant at the hold period;
* ``export.json``: what was exported (scenario, controller, hold rule and period, the
  parameters, the files and their SHA-256).
* ``README.txt`` (:func:`readme_text`): the first steps: the stop time and the step, and
  how to run ``system.ssp`` in fmpy's SSP runner and in libcosim (its log level set).

The SSP carries the FMI 2.0 archives because its readers are FMI 1.0/2.0 masters (SSP 1.0
predates FMI 3.0). Each binding is written twice, with the same values, because the two
readers tried take different ones: fmpy 0.3.32's runner applies a system-level binding
(names ``plant.D1``), when passed as ``parameter_set``; libcosim (libcosimpy 0.0.6) applies
component-level bindings (names ``D1``) and ignores system-level ones and the ``prefix``
attribute. The step size is in the default experiment's OSP annotation
(``osp:FixedStepAlgorithm baseStepSize``), which libcosim reads, so libcosim runs the
``.ssp`` archive as it is: no OspSystemStructure.xml is needed (and none is written).
"""

from __future__ import annotations

import json
import shutil
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from pycontrol.cache import atomic_write, file_digest
from pycontrol.export.controller_fmu import ExportError, build_controller_fmu

#: The plant's connectors in the SSD: its inputs, then the outputs a user reads.
PLANT_INPUTS = ("u1", "u2")
PLANT_OUTPUTS = ("q1", "q2", "qd1", "qd2", "tau1", "tau2", "x", "y")
#: The files :func:`export_scenario` writes, by role.
FILES = {"plant": "ServoArm.fmu", "plant_fmi2": "ServoArm-fmi2.fmu", "controller": "Controller.fmu",
         "controller_fmi2": "Controller-fmi2.fmu", "system": "system.ssp", "manifest": "export.json",
         "readme": "README.txt"}
#: The controller exported when none is named: the paper's.
DEFAULT_CONTROLLER = "gnn"  # the project's default learned controller (registry.DEFAULT_LEARNED)

_NAMESPACES = ('xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
               'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
               'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
               'xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"')


def _parameter_binding(params: dict[str, float], prefix: str, indent: str) -> str:
    rows = "\n".join(f'{indent}        <ssv:Parameter name={quoteattr(prefix + k)}><ssv:Real value="{float(v)!r}"/>'
                     "</ssv:Parameter>" for k, v in params.items())
    return (f"{indent}<ssd:ParameterBindings>\n{indent}  <ssd:ParameterBinding>\n{indent}    <ssd:ParameterValues>\n"
            f'{indent}      <ssv:ParameterSet version="1.0" name="plant">\n{indent}       <ssv:Parameters>\n{rows}\n'
            f"{indent}       </ssv:Parameters>\n{indent}      </ssv:ParameterSet>\n{indent}    </ssd:ParameterValues>\n"
            f"{indent}  </ssd:ParameterBinding>\n{indent}</ssd:ParameterBindings>")


def _connectors(names, kind: str, indent: str) -> str:
    return "\n".join(f'{indent}<ssd:Connector name="{n}" kind="{kind}"><ssc:Real/></ssd:Connector>' for n in names)


def system_structure(*, name: str, description: str, params: dict[str, float], stop_time: float, step: float,
                     plant_source: str, controller_source: str) -> str:
    """SystemStructure.ssd (SSP 1.0) of the controller driving the plant (see the module
    docstring); ``params`` are the plant's parameter values, ``*_source`` the FMUs' paths
    inside the archive."""
    i = "      "
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription {_NAMESPACES}
    version="1.0" name={quoteattr(name)} generationTool="pycontrol export">
  <ssd:System name="system" description={quoteattr(description)}>
{_parameter_binding(params, "plant.", "    ")}
    <ssd:Elements>
      <ssd:Component name="controller" source={quoteattr(controller_source)} type="application/x-fmu-sharedlibrary">
        <ssd:Connectors>
{_connectors(PLANT_INPUTS, "output", i + "    ")}
        </ssd:Connectors>
      </ssd:Component>
      <ssd:Component name="plant" source={quoteattr(plant_source)} type="application/x-fmu-sharedlibrary">
        <ssd:Connectors>
{_connectors(PLANT_INPUTS, "input", i + "    ")}
{_connectors(PLANT_OUTPUTS, "output", i + "    ")}
        </ssd:Connectors>
{_parameter_binding(params, "", i + "  ")}
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
{chr(10).join(f'      <ssd:Connection startElement="controller" startConnector="{n}" endElement="plant" endConnector="{n}"/>' for n in PLANT_INPUTS)}
    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0.0" stopTime="{float(stop_time)!r}">
    <ssd:Annotations>
      <ssc:Annotation type="com.opensimulationplatform">
        <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="{float(step)!r}"/></osp:Algorithm>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""


def write_system_ssp(path: str | Path, *, plant_fmu: str | Path, controller_fmu: str | Path, params: dict[str, float],
                     stop_time: float, step: float, name: str = "system", description: str = "") -> Path:
    """Write an SSP 1.0 archive: ``SystemStructure.ssd`` (:func:`system_structure`) and the two
    FMI 2.0 FMUs under ``resources/``. Returns the path."""
    plant_source, controller_source = f"resources/{Path(plant_fmu).name}", f"resources/{Path(controller_fmu).name}"
    ssd = system_structure(name=name, description=description, params=params, stop_time=stop_time, step=step,
                           plant_source=plant_source, controller_source=controller_source)
    path = Path(path)
    tmp = path.with_name(f".{path.name}.part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(zipfile.ZipInfo("SystemStructure.ssd", date_time=(2001, 9, 10, 0, 0, 0)), ssd)
        for source, fmu in ((controller_source, controller_fmu), (plant_source, plant_fmu)):
            z.writestr(zipfile.ZipInfo(source, date_time=(2001, 9, 10, 0, 0, 0)), Path(fmu).read_bytes())
    tmp.replace(path)
    return path


@dataclass
class Export:
    """What :func:`export_scenario` wrote.

    Attributes
    ----------
    files : role (:data:`FILES`) -> path.
    controller : the registry name of the exported controller.
    t, u : the held commands the controller FMU gives: (N,) [s] hold instants, (N, 2) [rad].
    params : the plant's parameter values in the system (scenario plant, initial state).
    step, stop_time : the hold period and the last hold instant [s].
    left_out : role -> why it was not exported (an FMU given as a file of another source).
    """

    files: dict[str, Path]
    controller: str
    t: np.ndarray
    u: np.ndarray
    params: dict[str, float]
    step: float
    stop_time: float
    left_out: dict[str, str] = field(default_factory=dict)


def export_scenario(scenario, *, out_dir: str | Path, base_dir: str | Path = ".", controller: str = DEFAULT_CONTROLLER,
                    fmu_cache=None, network_cache=None, platforms=None, log=None,
                    plant_fmu: str | Path | None = None) -> Export:
    """Write the FMUs, ``system.ssp`` and ``export.json`` of ``scenario`` into ``out_dir``.

    Parameters
    ----------
    scenario : a validated :class:`pycontrol.experiment.scenario.Scenario`.
    out_dir : the folder to write (created).
    base_dir : the scenario file's folder (CSV paths, saved network files).
    controller : the registry name of the controller to export (any of
        :data:`pycontrol.experiment.registry.REGISTRY`; default the project's, ``gnn``).
    fmu_cache : the :class:`pycontrol.cache.Cache` of the plant FMUs (default the environment's).
    network_cache : a :class:`pycontrol.cache.Cache` for trained networks, or None (train).
    platforms : the platforms the four FMUs carry binaries for
        (:func:`pycontrol.plant.fmu.build.resolve_platforms`; default all this machine can build).
    log : callable taking progress lines, or None.
    plant_fmu : a plant FMU from elsewhere (a file): the network is trained on it and it is
        exported as its own FMI version alone (the other version, and with an FMI 3.0
        file ``system.ssp``, are left out, said in the log, ``export.json`` and
        ``README.txt``); default both versions built from the scenario's plant package.
    """
    from pycontrol.cache import current
    from pycontrol.experiment import registry
    from pycontrol.experiment.runner import Session
    from pycontrol.plant import Fmu, default_fmu

    if controller not in registry.REGISTRY:
        raise ExportError(f"unknown controller {controller!r}; known: {', '.join(registry.REGISTRY)}")
    kind = registry.kind(controller)
    if kind.repeats:
        # its command is the table the trials on the plant left, sampled at the hold
        # instants: there is no continuous form (Controller.function) to generate as C
        raise ExportError(f"{controller}: {kind.label} cannot be exported: it is a table of held commands learned by "
                          "repeating the test motion on the plant, with no continuous form to generate as C")
    if kind.learned and controller not in scenario.controllers.networks and scenario.training is None:
        raise ExportError(f"{scenario.name}: {kind.label} needs a network, and the scenario has no [training] table "
                          f"to train one (nor controllers.networks.{controller} naming a saved network)")
    from pycontrol.plant.fmu.build import resolve_platforms

    platforms = resolve_platforms(platforms)  # a missing cross compiler named before any training
    fmu_cache = fmu_cache if fmu_cache is not None else current()
    plants, left_out = _plants(scenario, plant_fmu, fmu_cache=fmu_cache, platforms=platforms, log=log)
    session_plant = Path(plant_fmu) if plant_fmu is not None else plants[3]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {role: out / name for role, name in FILES.items() if role not in left_out}
    for role in left_out:  # an earlier export's file of another source must not stay beside these
        (out / FILES[role]).unlink(missing_ok=True)
    with Fmu(session_plant) as fmu:
        session = Session(scenario, base_dir=Path(base_dir), fmu=fmu, cache=network_cache, log=log)
        network = session.network(controller)[0] if kind.learned else None
        source = session.sources(fmu_given=plant_fmu is not None)["plant"]
        source.pop("parameters")
    built = kind.build(session.model, network)
    sim = scenario.simulation
    if log:
        log(f"evaluating {kind.label} along the trajectory ({sim.hold_rule} over {sim.hold:g} s holds)")
    quadrature = built.hold_quadrature(session.trajectory, dt=sim.hold, hold=sim.hold_rule)
    held = quadrature.apply()
    about = f"scenario {scenario.name}"
    for role, version in (("controller", 3), ("controller_fmi2", 2)):
        if log:
            log(f"building {files[role].name} (FMI {version}.0)")
        build_controller_fmu(files[role], built, quadrature, fmi_version=version, about=about, platforms=platforms,
                             objects=fmu_cache)
    for role, version in (("plant", 3), ("plant_fmi2", 2)):
        if role in files:
            shutil.copyfile(plants[version], files[role])
    params = {**session.params, **session.trajectory.initial_state}
    params = {k: float(v) for k, v in params.items()}
    unknown = sorted(set(params) - set(fmu.parameters))
    if unknown:
        raise ExportError(f"{scenario.name}: the plant FMU has no parameter {', '.join(unknown)}: the system's "
                          "parameter bindings would name what the FMU does not have")
    stop_time, step = float(held.t[-1]), float(sim.hold)
    if "system" in files:
        write_system_ssp(files["system"], plant_fmu=files["plant_fmi2"], controller_fmu=files["controller_fmi2"],
                         params=params, stop_time=stop_time, step=step, name=scenario.name,
                         description=f"{kind.label} (Controller-fmi2.fmu) drives the plant (ServoArm-fmi2.fmu) along "
                                     f"the objective trajectory of {about}")
    manifest = {"scenario": scenario.name, "controller": controller, "label": kind.label,
                "hold_rule": sim.hold_rule, "hold_s": step, "stop_time_s": stop_time, "holds": int(held.t.size),
                "plant_parameters": params, "plant_source": source, "left_out": left_out,
                "files": {role: {"name": p.name, "sha256": file_digest(p)} for role, p in files.items()
                          if role not in ("manifest", "readme")}}
    atomic_write(files["manifest"], (json.dumps(manifest, indent=1, sort_keys=True) + "\n").encode())
    atomic_write(files["readme"], readme_text(scenario=scenario.name, label=kind.label, stop_time=stop_time,
                                              step=step, holds=int(held.t.size), left_out=left_out).encode())
    for path in files.values():
        path.chmod(0o644)  # for other users' tools too (atomic_write's temporary files are private)
    return Export(files=files, controller=controller, t=held.t, u=held.u, params=params, step=step,
                  stop_time=stop_time, left_out=dict(left_out))


def _plants(scenario, plant_fmu, *, fmu_cache, platforms, log) -> tuple[dict[int, Path], dict[str, str]]:
    """The plant archives to export, by FMI version, and the roles left out with why.

    Both versions are built from the scenario's plant package. A ``plant_fmu`` given as a
    file is exported as its own version; the other version is built from the scenario's
    plant package when the file records that package as its source (same SHA-256), and is
    left out otherwise: it cannot be built from a file, and without an FMI 2.0 plant there
    is no ``system.ssp`` (mixing sources is what this avoids).
    """
    from pycontrol.experiment.tables import plant_package
    from pycontrol.plant import Fmu, default_fmu

    package = plant_package(scenario)
    if plant_fmu is None:
        return {version: default_fmu(fmu_cache, fmi_version=version, platforms=platforms, log=log, modelica=package)
                for version in (3, 2)}, {}
    from fmpy import read_model_description

    version = int(read_model_description(str(plant_fmu)).fmiVersion.split(".")[0])
    with Fmu(plant_fmu) as given:
        recorded = given.source
    if recorded is not None and recorded.get("sha256") == package.digest:
        if log:
            log(f"export: the FMU given records {package.label()} as its source: the FMI {5 - version}.0 plant is "
                "built from it")
        other = default_fmu(fmu_cache, fmi_version=5 - version, platforms=platforms, log=log, modelica=package)
        return {version: Path(plant_fmu), 5 - version: other}, {}
    why = f"the plant is the FMU given ({plant_fmu}, FMI {version}.0), which does not record " \
          f"{package.label()} as its source, and the FMI {5 - version}.0 plant cannot be built from a file"
    left_out = {"plant_fmi2" if version == 3 else "plant": why}
    if version == 3:
        left_out["system"] = why + "; system.ssp needs an FMI 2.0 plant"
    if log:
        for role, reason in left_out.items():
            log(f"export: {FILES[role]} left out: {reason}")
    return {version: Path(plant_fmu)}, left_out


def readme_text(*, scenario: str, label: str, stop_time: float, step: float, holds: int,
                left_out: dict[str, str] | None = None) -> str:
    """The export folder's ``README.txt``: what is in it, the stop time and the step, and
    how to run ``system.ssp`` in fmpy's SSP runner (which runs 1 s unless told the stop time)
    and in libcosim (its log level set first: at the default level it prints dozens of
    info lines). The snippets run from the export folder."""
    ns = round(stop_time * 1e9)
    return f"""\
Exported by `pycontrol export`: scenario {scenario}, controller {label}.

  ServoArm.fmu, ServoArm-fmi2.fmu        the plant (FMI 3.0, FMI 2.0)
  Controller.fmu, Controller-fmi2.fmu    the controller: the objective trajectory and {label},
                                         Co-Simulation, outputs u1, u2 held per step
  system.ssp                             SSP 1.0: Controller-fmi2.fmu drives ServoArm-fmi2.fmu,
                                         with the scenario's plant parameters and initial state
  export.json                            what was exported, the files' SHA-256

Stop time: {stop_time!r} s (the last hold instant). Step: {step!r} s (the hold: {holds} holds).
Run the system from 0 to the stop time at that step; the controller's table ends there.

fmpy's SSP runner (pass the stop time and the step: without them it runs 1 s; pass the
system's parameter bindings as parameter_set):

    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssd
    binding = read_ssd("system.ssp").system.parameterBindings[0].parameterValues[0]
    r = simulate_ssp("system.ssp", stop_time={stop_time!r}, step_size={step!r}, parameter_set=binding)
    print(r["plant.q1"][-1], r["plant.x"][-1])

libcosim (Python: libcosimpy; FMI 2.0; its clock counts nanoseconds; the step is read from
system.ssp; set the log level before anything else, or it prints its info and debug lines):

    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_ssp_file("system.ssp")
    observer = CosimObserver.create_last_value(); ex.add_observer(observer)
    plant = ex.slave_index_from_instance_name("plant")
    vr = {{v.name.decode(): v.reference for v in ex.slave_variables(plant)}}
    ex.simulate_until(target_time={ns})
    print(observer.last_real_values(plant, [vr["q1"], vr["q2"]]))

More: the README of pycontrol, "Using the FMUs elsewhere".
""" + "".join(f"\nLeft out: {FILES[role]}: {why}.\n" for role, why in (left_out or {}).items())
