"""The controller FMU alone (issue 12): the feedforward controller and its objective
trajectory as generated C, FMI 3.0 and FMI 2.0 Co-Simulation (``small_controller``: the
nominal inverse along a 1 s circle; the Table 1 case 1 export is in tests/test_export.py).

* It passes fmpy's validator and declares what it is: Co-Simulation only, no inputs, no
  parameters, outputs ``u1 u2`` [rad] that depend on nothing, the default experiment of
  the trajectory at the hold period.
* Stepped by fmpy's own Co-Simulation loop (``fmpy.simulate_fmu``, an importer we did not
  write), and by a second importer, fmi-sim, it gives :meth:`Controller.command` to the last
  bit, every hold: the C evaluates the controller's CasADi form at the tabulated nodes and
  sums as :class:`HoldQuadrature.apply` does. Also on clocks that drift off the hold
  instants (masters accumulate ``time += step``), with steps of half a hold, and past the end.
* The call sequence is the plant's state machine (the same shared code): refusals with a
  logged message, Model Exchange refused at instantiation, nothing can be set, start
  times before the trajectory refused, FMU states rewind it.
"""

import math
import subprocess

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from pycontrol.plant import Fmu
from test_fmu_importers import _fmi_sim
from test_fmu_robustness import RawFmu, _refused

VERSIONS = [3, 2]


@pytest.fixture(scope="module", params=VERSIONS, ids=["fmi3", "fmi2"])
def version(request):
    return request.param


@pytest.fixture(scope="module")
def opened(small_controller, version):
    with Fmu(small_controller[2][version]) as f:
        yield f


def test_validates_and_declares_a_feedforward_co_simulation(small_controller, opened, version):
    _, quadrature, paths = small_controller
    assert validate_fmu(str(paths[version])) == []
    d = opened.description
    assert d.fmiVersion == f"{version}.0" and d.modelExchange is None and d.coSimulation is not None
    variables = {v.name: v for v in d.modelVariables}
    # FMI 2.0: the independent variable is implicit (pycontrol.plant.fmu.description)
    assert set(variables) == ({"time", "u1", "u2"} if version == 3 else {"u1", "u2"})
    for name in ("u1", "u2"):
        v = variables[name]
        assert (v.causality, v.variability, v.declaredType.unit) == ("output", "discrete", "rad")
    assert all(out.dependencies == [] for out in d.outputs)  # feedforward: on nothing
    e = d.defaultExperiment
    assert float(e.startTime) == 0.0 and float(e.stopTime) == quadrature.t[-1] and float(e.stepSize) == 1e-3
    assert "nominal inverse" in d.description and "'average'" in d.description


def test_fmpy_steps_it_to_the_command_to_the_last_bit(small_controller, version):
    controller, quadrature, paths = small_controller
    r = fmpy.simulate_fmu(str(paths[version]), stop_time=quadrature.t[-1], output_interval=1e-3, step_size=1e-3)
    np.testing.assert_array_equal(r["time"], quadrature.t)
    # Controller.command itself, from the trajectory (the nodes chosen again)
    np.testing.assert_array_equal(np.column_stack([r["u1"], r["u2"]]), controller.command(_trajectory(), dt=1e-3).u)


@pytest.mark.parametrize("rule", ["midpoint", "start"])
def test_the_other_hold_rules_too(small_controller, rule, tmp_path):
    from pycontrol.export.controller_fmu import build_controller_fmu

    controller = small_controller[0]
    trajectory = _trajectory()
    path = build_controller_fmu(tmp_path / "c.fmu", controller, controller.hold_quadrature(trajectory, hold=rule))
    r = fmpy.simulate_fmu(str(path), stop_time=1.0, output_interval=1e-3, step_size=1e-3)
    np.testing.assert_array_equal(np.column_stack([r["u1"], r["u2"]]), controller.command(trajectory, hold=rule).u)
    assert f"(hold rule {rule!r})" in fmpy.read_model_description(str(path)).description


def _trajectory():
    from pycontrol.motion.paths import Circle
    from pycontrol.motion.trajectory import fixed_period

    return fixed_period(Circle((0.28, 0.12), 0.02), period=1.0)


def _step_through(fmu, times, steps):
    """u after initialization at times[0], then after each doStep(times[k], steps[k])."""
    raw = RawFmu(fmu, "CoSimulation")
    try:
        raw.fmu.enterInitializationMode(startTime=times[0])
        u = [raw.fmu.getFloat64([1, 2])]  # outputs are known in initialization mode
        raw.fmu.exitInitializationMode()
        for t, h in zip(times, steps):
            raw.fmu.doStep(t, h)
            u.append(raw.fmu.getFloat64([1, 2]))
        assert not raw.errors()
        return np.array(u)
    finally:
        raw.free()


def test_the_hold_is_found_on_drifting_clocks_half_steps_and_past_the_end(small_controller, opened):
    _, quadrature, _ = small_controller
    u = quadrature.apply().u
    n = quadrature.t.size
    for drift in (-1e-10, 1e-10):  # clocks running slow or fast (1e-7 of a hold at the end)
        clock = quadrature.t * (1 + drift)
        np.testing.assert_array_equal(_step_through(opened, clock[:-1], np.diff(clock)), u)
    halves = 0.5e-3 * np.arange(2 * (n - 1))
    got = _step_through(opened, halves, np.full(halves.size, 0.5e-3))
    np.testing.assert_array_equal(got[::2], u)  # at t_k: hold k
    np.testing.assert_array_equal(got[1::2], u[:-1])  # mid-hold: still hold k
    beyond = _step_through(opened, [quadrature.t[-1], quadrature.t[-1] + 0.25], [0.25, 1e3])
    np.testing.assert_array_equal(beyond, np.repeat(u[-1:], 3, axis=0))  # the last command goes on


def test_fmi_sim_steps_it_to_the_command(small_controller, version, tmp_path):
    """A second importer (fmi-sim, pure Rust): its Co-Simulation loop of either version."""
    _, quadrature, paths = small_controller
    out = tmp_path / "out.csv"
    proc = subprocess.run([_fmi_sim(), "--model", str(paths[version]), "-o", str(out), "co-simulation",
                           "--output-interval", "0.001", "-s", "0", "-f", repr(float(quadrature.t[-1]))],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    data = np.genfromtxt(out, delimiter=",", names=True)
    k = np.rint(data["time"] / 1e-3).astype(int)
    assert np.abs(data["time"] - quadrature.t[k]).max() < 1e-12 and k[-1] == quadrature.t.size - 1
    np.testing.assert_array_equal(np.column_stack([data["u1"], data["u2"]]), quadrature.apply().u[k])


def test_calls_are_refused_with_a_logged_message(opened, version):
    prefix = f"fmi{version}"
    raw = RawFmu(opened, "CoSimulation")
    try:
        assert _refused(raw, raw.fmu.doStep, 0.0, 1e-3) == f"{prefix}DoStep: not allowed when the instance is instantiated"
        assert "cannot be set (the controller has no inputs or parameters)" in _refused(raw, raw.fmu.setFloat64, [1], [0.5])
        assert "startTime = -1 s must be finite and >= 0" in _refused(raw, raw.fmu.enterInitializationMode, None, -1.0)
        raw.fmu.enterInitializationMode(startTime=0.0, stopTime=2e-3)
        raw.fmu.exitInitializationMode()
        assert "unknown value reference 7" in _refused(raw, raw.fmu.getFloat64, [7])
        assert "currentCommunicationPoint = 0.5 s but the FMU is at 0 s" in _refused(raw, raw.fmu.doStep, 0.5, 1e-3)
        assert "must be finite and > 0" in _refused(raw, raw.fmu.doStep, 0.0, math.nan)
        raw.fmu.doStep(0.0, 1e-3)
        raw.fmu.doStep(1e-3, 1e-3)
        assert "goes past stopTime" in _refused(raw, raw.fmu.doStep, 2e-3, 1e-3)
        raw.fmu.terminate()
        assert "terminated" in _refused(raw, raw.fmu.doStep, 2e-3, 1e-3)
    finally:
        raw.free()


def test_model_exchange_instantiation_is_refused_by_the_fmu(opened, version):
    """Through the binary's own Model Exchange instantiation (its description has none, so
    importers do not offer it): NULL, with the reason logged."""
    from fmpy.fmi2 import FMU2Model
    from fmpy.fmi3 import FMU3Model

    from pycontrol.plant.fmi_versions import Fmi2AsFmi3

    messages = []
    kwargs = dict(guid=opened.description.guid, unzipDirectory=opened._dir, modelIdentifier="Controller",
                  instanceName="me")
    with pytest.raises(Exception, match="Failed to instantiate"):
        if version == 3:
            from fmpy.fmi3 import fmi3LogMessageCallback

            fmu = FMU3Model(**kwargs)
            try:
                fmu.instantiate(logMessage=lambda _e, _s, _c, m: messages.append(m.decode()))
            finally:
                fmu.freeLibrary()
        else:
            Fmi2AsFmi3(FMU2Model(**kwargs), lambda _s, m: messages.append(m), False)
    assert messages == ["this FMU is Co-Simulation only: it has no Model Exchange interface"]


def test_fmu_state_rewinds_the_controller(opened, small_controller, version):
    u = small_controller[1].apply().u
    raw = RawFmu(opened, "CoSimulation")
    fmu = raw.fmu if version == 3 else raw.fmu.fmu  # fmpy's own object, FMI 3.0 or 2.0 names
    get_state, set_state, free_state = ((fmu.getFMUState, fmu.setFMUState, fmu.freeFMUState) if version == 3
                                        else (fmu.getFMUstate, fmu.setFMUstate, fmu.freeFMUstate))
    try:
        raw.fmu.enterInitializationMode()
        raw.fmu.exitInitializationMode()
        for k in range(3):
            raw.fmu.doStep(k * 1e-3, 1e-3)
        state = get_state()
        for k in range(3, 10):
            raw.fmu.doStep(k * 1e-3, 1e-3)
        assert list(raw.fmu.getFloat64([1, 2])) == list(u[10])
        set_state(state)
        assert list(raw.fmu.getFloat64([1, 2])) == list(u[3]) and raw.fmu.getFloat64([0])[0] == 3e-3
        raw.fmu.doStep(3e-3, 1e-3)
        assert list(raw.fmu.getFloat64([1, 2])) == list(u[4])
        free_state(state)
    finally:
        raw.free()
