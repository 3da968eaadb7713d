"""The FMI 2.0 plant in two third-party co-simulation masters that take FMI 1.0/2.0
Co-Simulation only: fmpy's SSP runner (``fmpy.ssp.simulation.simulate_ssp``) and DNV's
libcosim (``libcosimpy``), on the plant validation's 2 s sine commands, against
``pycontrol.plant.simulate`` (one ``fmi2DoStep`` per 1 ms hold, commands ``u[k]`` held
over ``[t[k], t[k+1])``).

How each master steps and holds inputs (read from fmpy 0.3.32's ``fmpy/ssp/simulation.py``
and libcosimpy 0.0.6's API, and confirmed by the replays below):

* fmpy's SSP runner: a fixed-step Jacobi loop. Each step sets every component's inputs
  from its connector values, calls ``fmi2DoStep(time, step_size)``, then copies outputs to
  connected inputs; the time is accumulated (``time += step_size``); connectors start at
  0.0. A system input given as a function of time (``input={"u1": f}``) reaches the plant
  one step late: the plant holds ``0`` over the first step and ``f(t[k-1])`` over step k.
  Its result row at ``time`` holds the connector values after the step from ``time``.
  So the runner, fed the commands ``u(t[k])``, gives the plant the hold ``u[k-1]``.
* libcosim: a fixed-step master on an integer nanosecond clock; values set through its
  override manipulator are applied before the next ``fmi2DoStep``, which goes from the
  communication point ``k * step_ns / 1e9`` s to the next one (step = their difference).
  Overriding ``u1, u2`` with ``u[k]`` before step k holds them exactly as pycontrol does:
  ``simulate`` on libcosim's grid ``k * step_ns / 1e9`` gives identical joint angles.

Both therefore run the FMU under a known hold; replaying their clock and hold through
fmpy (``master_replay.replay``, or ``simulate`` on libcosim's grid) must give the same joint
angles to 1e-12 rad (measured: identical), and on pycontrol's own grid (``simulate`` on
``np.arange``, same hold) they differ only by their clocks' rounding of the communication
points (~1e-19 s per step), which moves the embedded integrator's step-size choices:
measured up to 1.6e-10 rad (big friction), bound 1e-9 rad.
"""

import zipfile

import numpy as np
import pytest

from master_replay import replay
from pycontrol.plant import simulate
from pycontrol.plant.validation import PARAMETER_SETS, sine_commands

CASES = ["paper", "big friction (D=8, mu=0.32)"]
STEP = 1e-3
#: joint angles [rad]: master vs pycontrol.plant under the same hold (clock rounding only)
Q_CLOCK_BOUND = 1e-9

SSD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="plant_alone">
  <ssd:System name="system" description="The plant alone, commands from the system inputs">
    <ssd:Connectors>
      <ssd:Connector name="u1" kind="input"><ssc:Real/></ssd:Connector>
      <ssd:Connector name="u2" kind="input"><ssc:Real/></ssd:Connector>
      <ssd:Connector name="q1" kind="output"><ssc:Real/></ssd:Connector>
      <ssd:Connector name="q2" kind="output"><ssc:Real/></ssd:Connector>
    </ssd:Connectors>
    <ssd:ParameterBindings>
      <ssd:ParameterBinding>
        <ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="plant">
            <ssv:Parameters>
{parameters}
            </ssv:Parameters>
          </ssv:ParameterSet>
        </ssd:ParameterValues>
      </ssd:ParameterBinding>
    </ssd:ParameterBindings>
    <ssd:Elements>
      <ssd:Component name="plant" source="resources/ServoArm-fmi2.fmu" type="application/x-fmu-sharedlibrary">
        <ssd:Connectors>
          <ssd:Connector name="u1" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="u2" kind="input"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="q1" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="q2" kind="output"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startConnector="u1" endElement="plant" endConnector="u1"/>
      <ssd:Connection startConnector="u2" endElement="plant" endConnector="u2"/>
      <ssd:Connection startElement="plant" startConnector="q1" endConnector="q1"/>
      <ssd:Connection startElement="plant" startConnector="q2" endConnector="q2"/>
    </ssd:Connections>
  </ssd:System>
</ssd:SystemStructureDescription>
"""


def write_plant_ssp(path, fmu_path, params: dict) -> str:
    """A minimal SSP 1.0 archive: the FMI 2.0 plant alone, its inputs and joint angles as the
    system's connectors, ``params`` as a parameter binding (names ``plant.<parameter>``)."""
    parameters = "\n".join(f'              <ssv:Parameter name="plant.{k}"><ssv:Real value="{v!r}"/></ssv:Parameter>'
                           for k, v in params.items())
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", SSD.replace("{parameters}", parameters))
        z.write(fmu_path, "resources/ServoArm-fmi2.fmu")
    return str(path)


@pytest.mark.parametrize("case", CASES)
def test_fmpy_ssp_runner_runs_the_fmi2_plant(fmu2, fmu2_path, tmp_path, case):
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssd

    t, u = sine_commands(2.0)
    params = PARAMETER_SETS[case] or {"D1": 0.008}  # a binding in every case: the paper's own D1
    ssp = write_plant_ssp(tmp_path / "plant.ssp", fmu2_path, params)
    ssd = read_ssd(ssp)  # validates SystemStructure.ssd against fmpy's SSP 1.0 schema
    parameter_set = ssd.system.parameterBindings[0].parameterValues[0]
    index = {"u1": 0, "u2": 1}
    commands = {name: (lambda time, j=j: u[min(int(round(time / STEP)), t.size - 1), j]) for name, j in index.items()}
    result = simulate_ssp(ssp, stop_time=t[-1], step_size=STEP, parameter_set=parameter_set, input=commands)
    # row k: after the step from t[k]; the runner may take one extra step past stop_time
    n = t.size - 1
    q_ssp = np.vstack([[0.0, 0.0], np.column_stack([result["q1"], result["q2"]])[:n]])
    times = np.concatenate([[0.0], np.cumsum(np.full(n, STEP))])  # the runner's accumulated clock
    assert np.abs(result["time"][:n] - times[:n]).max() == 0
    hold = np.vstack([[0.0, 0.0], u[:-1]])  # one step late, from 0: module docstring
    replayed = replay(fmu2, hold, times, STEP, params)
    ours = simulate(hold, t=t, params=params, interface="CoSimulation", fmu=fmu2)
    clock = np.abs(q_ssp - ours.q).max()
    print(f"fmpy SSP runner [{case}]: max|q - replay| = {np.abs(q_ssp - replayed).max():.2e} rad, "
          f"max|q - pycontrol CS (same hold)| = {clock:.2e} rad, "
          f"vs pycontrol CS on the intended hold: {np.abs(q_ssp - simulate(u, t=t, params=params, interface='CoSimulation', fmu=fmu2).q).max():.2e} rad")
    np.testing.assert_allclose(q_ssp, replayed, rtol=0, atol=1e-12)
    assert clock <= Q_CLOCK_BOUND


@pytest.mark.parametrize("case", CASES)
def test_libcosim_runs_the_fmi2_plant_with_held_commands(fmu2, fmu2_path, case):
    from libcosimpy.CosimEnums import CosimExecutionState
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    t, u = sine_commands(2.0)
    params = PARAMETER_SETS[case]
    vr = fmu2.vr
    step_ns = 1_000_000  # libcosim's clock: integer nanoseconds
    execution = CosimExecution.from_step_size(step_size=step_ns)
    plant = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmu2_path), instance_name="plant"))
    assert plant >= 0
    override = CosimManipulator.create_override()
    observer = CosimObserver.create_last_value()
    assert execution.add_manipulator(override) and execution.add_observer(observer)
    for name, value in params.items():
        assert execution.real_initial_value(plant, vr[name], float(value))
    for j, name in enumerate(("u1", "u2")):
        assert execution.real_initial_value(plant, vr[name], float(u[0, j]))
    q = np.empty((t.size, 2))
    q[0] = 0.0
    for k in range(t.size - 1):
        assert override.slave_real_values(plant, [vr["u1"], vr["u2"]], [float(u[k, 0]), float(u[k, 1])])
        assert execution.step()
        q[k + 1] = observer.last_real_values(plant, [vr["q1"], vr["q2"]])
    status = execution.status()
    assert status.current_time == (t.size - 1) * step_ns
    assert CosimExecutionState(status.state) != CosimExecutionState.ERROR
    times = np.arange(t.size) * step_ns / 1e9  # libcosim's conversion of its clock to seconds
    replayed = simulate(u, t=times, params=params, interface="CoSimulation", fmu=fmu2).q
    ours = simulate(u, t=t, params=params, interface="CoSimulation", fmu=fmu2)
    clock = np.abs(q - ours.q).max()
    print(f"libcosim [{case}]: max|q - pycontrol CS on its clock| = {np.abs(q - replayed).max():.2e} rad, "
          f"max|q - pycontrol CS| = {clock:.2e} rad")
    np.testing.assert_allclose(q, replayed, rtol=0, atol=1e-12)
    assert clock <= Q_CLOCK_BOUND
