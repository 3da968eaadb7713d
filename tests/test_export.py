"""``pycontrol export``: Table 1 case 1 as FMUs and an SSP system, run by two third-party
co-simulation masters over the whole 10 s, against ``pycontrol run`` of the same scenario
(``run_scenario``: ``result.controllers[name].run``), for a model-based controller
(``nominal``, exported through the CLI) and a learned one (``gnn_fc``; its network trained
once for the run, through the shared cache).

How each master steps and holds (tests/test_fmu_masters.py measured it on the plant alone;
the same holds with the controller FMU in the loop):

* libcosim (libcosimpy 0.0.6) reads ``system.ssp`` itself: the component-level parameter
  bindings, the step size from the OSP annotation. During initialization it passes the
  controller's initial outputs ``u[0]`` to the plant, and after each step the outputs at
  ``t_{k+1}``, ``u[k+1]``, which the plant holds over the next step: the hold semantics of
  ``pycontrol run``. Its clock is integer nanoseconds (communication points ``k 1e6 / 1e9``
  s instead of ``1e-3 k``), which moves the plant's embedded step-size choices only:
  measured 6e-15 rad against ``pycontrol run`` (bound 1e-9 rad), and identical (0 rad) to
  ``pycontrol.plant.simulate`` on its own clock.
* fmpy 0.3.32's SSP runner starts every connector at 0.0 and passes outputs on after each
  step, so the plant holds ``0`` rad over the first step, then ``u[k]`` over step k (the
  controller's output after step k-1). The hold semantics differ in that first
  millisecond: the servo is kicked toward 0 rad with saturated torque and recovers in the
  closed loop, measured 8.5e-5 rad at most (at 34 ms), below 1e-9 rad after 1 s. Replaying
  that hold on its accumulated clock through the same FMU gives its joint angles to
  1e-12 rad (identical), and on pycontrol's own grid to 1e-9 rad (clock rounding only).
"""

import json
import xml.etree.ElementTree as ET
import zipfile

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from master_replay import replay
from pycontrol.cli import main
from pycontrol.experiment.runner import run_scenario
from pycontrol.experiment.scenario import load
from pycontrol.export.system import export_scenario
from pycontrol.plant import Fmu, default_fmu, simulate

SCENARIO = "table1_case1"
CONTROLLERS = ["nominal", "gnn_fc"]
#: joint angles [rad] and tool point [m] where the master holds as pycontrol does
SAME_HOLD_BOUND = 1e-9
#: fmpy's SSP runner: its first step holds 0 rad (measured 8.5e-5 rad, nominal and gnn_fc)
FIRST_STEP_BOUND = 2e-4
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}


@pytest.fixture(scope="module")
def exported(tmp_path_factory, cache):
    """name -> (export folder, the pycontrol run of the scenario with that controller)."""
    done = {}

    def get(name):
        if name not in done:
            folder = tmp_path_factory.mktemp(f"export_{name}")
            if name == "nominal":  # through the command line (its cache: the run's, from $PYCONTROL_CACHE)
                assert main(["export", SCENARIO, "--controller", name, "--out", str(folder)]) == 0
            else:
                export_scenario(load(SCENARIO), out_dir=folder, controller=name, fmu_cache=cache,
                                network_cache=cache)
            scenario = load(SCENARIO)
            scenario = scenario.model_copy(update={"controllers": scenario.controllers.model_copy(
                update={"compare": [name]})})
            # pycontrol run's plant: the cache's default FMU, which export copied
            result = run_scenario(scenario, fmu=folder / "ServoArm.fmu", cache=cache)
            assert result.controllers[name].ok, result.controllers[name].error
            done[name] = folder, result.controllers[name].run
        return done[name]

    return get


def _bindings(ssd: ET.Element, where: str) -> dict[str, float]:
    found = ssd.findall(f"{where}/ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/"
                        "ssv:ParameterSet/ssv:Parameters/ssv:Parameter", NS)
    return {p.get("name"): float(p.find("ssv:Real", NS).get("value")) for p in found}


def test_export_writes_the_fmus_and_a_system_with_the_scenario_s_parameters(exported, cache):
    from fmpy.ssp.ssd import read_ssd

    folder, run = exported("nominal")
    names = {p.name for p in folder.iterdir()}
    assert names == {"ServoArm.fmu", "ServoArm-fmi2.fmu", "Controller.fmu", "Controller-fmi2.fmu", "system.ssp",
                     "export.json", "README.txt"}
    for version, name in ((3, "ServoArm.fmu"), (2, "ServoArm-fmi2.fmu")):  # the shipped source's plant
        assert (folder / name).read_bytes() == default_fmu(cache, fmi_version=version).read_bytes()
    for name, version in (("Controller.fmu", "3.0"), ("Controller-fmi2.fmu", "2.0")):
        assert validate_fmu(str(folder / name)) == []
        assert fmpy.read_model_description(str(folder / name)).fmiVersion == version
    ssd = read_ssd(str(folder / "system.ssp"))  # fmpy validates it against the SSP 1.0 schema
    assert [(c.name, c.source) for c in ssd.system.elements] == [
        ("controller", "resources/Controller-fmi2.fmu"), ("plant", "resources/ServoArm-fmi2.fmu")]
    assert [(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections] == [
        ("controller", "u1", "plant", "u1"), ("controller", "u2", "plant", "u2")]
    with zipfile.ZipFile(folder / "system.ssp") as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
        assert z.read("resources/Controller-fmi2.fmu") == (folder / "Controller-fmi2.fmu").read_bytes()
        assert z.read("resources/ServoArm-fmi2.fmu") == (folder / "ServoArm-fmi2.fmu").read_bytes()
    # the parameters pycontrol run gave the plant: the scenario's, and the start on the trajectory
    assert {"q1_0", "q2_0", "qd1_0", "qd2_0", "D1", "mu2", "tau_max1"} <= set(run.params)
    assert _bindings(root, "ssd:System") == {f"plant.{k}": v for k, v in run.params.items()}
    assert _bindings(root, "ssd:System/ssd:Elements/ssd:Component[@name='plant']") == run.params
    experiment = root.find("ssd:DefaultExperiment", NS)
    assert float(experiment.get("startTime")) == 0.0 and float(experiment.get("stopTime")) == run.command.t[-1] == 10.0
    step = experiment.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
    assert float(step.get("baseStepSize")) == 1e-3
    manifest = json.loads((folder / "export.json").read_text())
    assert (manifest["controller"], manifest["hold_rule"], manifest["holds"]) == ("nominal", "average", 10001)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_the_controller_fmus_give_the_commands_pycontrol_run_held(exported, name):
    folder, run = exported(name)
    for fmu in ("Controller.fmu", "Controller-fmi2.fmu"):
        r = fmpy.simulate_fmu(str(folder / fmu), stop_time=10.0, output_interval=1e-3, step_size=1e-3)
        np.testing.assert_array_equal(np.column_stack([r["u1"], r["u2"]]), run.command.u)


def _libcosim(ssp):
    """Run ``ssp`` in libcosim as it is (its step size from the file) to its stop time;
    returns the controller's and the plant's outputs after every step, and the step [ns]."""
    from libcosimpy.CosimEnums import CosimExecutionState
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_ssp_file(str(ssp))
    observer = CosimObserver.create_last_value()
    assert execution.add_observer(observer)
    index = {i.name.decode(): i.index for i in execution.slave_infos()}
    vr = {v.name.decode(): v.reference for v in execution.slave_variables(index["plant"])}
    plant_refs = [vr[n] for n in ("q1", "q2", "x", "y")]
    rows = []
    for _ in range(10_000):
        assert execution.step()
        rows.append(observer.last_real_values(index["controller"], [1, 2])
                    + observer.last_real_values(index["plant"], plant_refs))
    status = execution.status()
    assert CosimExecutionState(status.state) != CosimExecutionState.ERROR
    assert status.current_time == 10_000 * 1_000_000  # 10 s on its nanosecond clock: the step was read
    return np.array(rows)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_libcosim_runs_the_system_as_pycontrol_run(exported, name):
    folder, run = exported(name)
    rows = _libcosim(folder / "system.ssp")
    u, q, xy = rows[:, :2], rows[:, 2:4], rows[:, 4:6]
    np.testing.assert_array_equal(u, run.command.u[1:])  # the controller's outputs at t_{k+1}
    ours = run.result
    joint = np.abs(q - ours.q[1:]).max()
    tool = np.abs(xy - ours.xy[1:]).max()
    with Fmu(folder / "ServoArm-fmi2.fmu") as plant:
        clock = np.arange(ours.t.size) * 1_000_000 / 1e9  # libcosim's communication points [s]
        replayed = simulate(run.command.u, t=clock, params=run.params, interface="CoSimulation", fmu=plant)
    print(f"libcosim [{name}]: max|q - pycontrol run| = {joint:.2e} rad, tool point {tool:.2e} m; "
          f"max|q - pycontrol.plant on its clock| = {np.abs(q - replayed.q[1:]).max():.2e} rad")
    assert joint <= SAME_HOLD_BOUND and tool <= SAME_HOLD_BOUND
    np.testing.assert_allclose(q, replayed.q[1:], rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_fmpy_ssp_runner_runs_the_system_with_its_first_step_at_zero(exported, name):
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssd

    folder, run = exported(name)
    ssp = folder / "system.ssp"
    parameter_set = read_ssd(str(ssp)).system.parameterBindings[0].parameterValues[0]
    result = simulate_ssp(str(ssp), stop_time=10.0, step_size=1e-3, parameter_set=parameter_set)
    n = run.command.t.size - 1  # row k: after the step from t_k (it may take one more past 10 s)
    q = np.column_stack([result["plant.q1"], result["plant.q2"]])[:n]
    xy = np.column_stack([result["plant.x"], result["plant.y"]])[:n]
    held = np.column_stack([result["plant.u1"], result["plant.u2"]])[:n]
    # row k's plant.u: the connector after step k, which the plant holds over step k + 1 ...
    np.testing.assert_array_equal(held[:-1], run.command.u[1:n])
    hold = np.vstack([[0.0, 0.0], run.command.u[1:n]])  # ... and over step 0 the connector's start, 0.0
    ours = run.result
    error = np.abs(q - ours.q[1:]).max(axis=1)
    tool = np.abs(xy - ours.xy[1:]).max()
    times = np.concatenate([[0.0], np.cumsum(np.full(n - 1, 1e-3))])  # the runner's clock: time += step
    assert np.abs(result["time"][:n] - times).max() == 0
    with Fmu(folder / "ServoArm-fmi2.fmu") as plant:
        replayed = replay(plant, np.vstack([hold, hold[-1:]]), np.append(times, times[-1] + 1e-3), 1e-3,
                          run.params)[1:]
        own_grid = simulate(np.vstack([hold, hold[-1:]]), t=ours.t, params=run.params, interface="CoSimulation",
                            fmu=plant).q[1:]
    late = int(np.argmax(error))
    print(f"fmpy SSP runner [{name}]: max|q - pycontrol run| = {error.max():.2e} rad at t = {ours.t[late + 1]:.3f} s "
          f"(tool point {tool:.2e} m), after 1 s {error[1000:].max():.2e} rad; its hold replayed: "
          f"{np.abs(q - replayed).max():.2e} rad on its clock, {np.abs(q - own_grid).max():.2e} rad on pycontrol's grid")
    assert 1e-6 < error.max() <= FIRST_STEP_BOUND  # the first step's kick: module docstring
    assert error[1000:].max() <= SAME_HOLD_BOUND  # died out in the closed loop
    np.testing.assert_allclose(q, replayed, rtol=0, atol=1e-12)
    assert np.abs(q - own_grid).max() <= SAME_HOLD_BOUND


def test_export_refuses_what_it_cannot_do(capsys, tmp_path):
    assert main(["export", SCENARIO, "--controller", "pid", "--out", str(tmp_path / "a")]) == 2
    assert "unknown controller 'pid'; known: taught, mtd, nominal" in capsys.readouterr().err
    broken = tmp_path / "broken.toml"
    broken.write_text('[path]\nkind = "circle"\n')
    assert main(["export", str(broken), "--out", str(tmp_path / "b")]) == 2
    assert "broken.toml" in capsys.readouterr().err
    assert main(["export", "fig7_corner", "--controller", "gnn_fc", "--out", str(tmp_path / "c")]) == 2
    assert "GNN-FC needs a network, and the scenario has no [training] table" in capsys.readouterr().err
    assert not any((tmp_path / d).exists() for d in "abc")
