"""The plant FMU against the Modelica model's reference simulation and an independent
NumPy implementation of eqs. 3-7, all under the same held commands (issue 2); each check
on the FMI 3.0 and the FMI 2.0 archive (``any_fmu``), and the two versions against each
other (issue 12)."""

import functools
import zipfile
from xml.etree import ElementTree

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

import arm_oracle
from pycontrol.plant import reference_simulate, simulate
from pycontrol.plant.validation import PARAMETER_SETS, Q_TOLERANCE, sine_commands


def test_fmpy_validation_reports_no_problem(any_fmu_path):
    assert validate_fmu(str(any_fmu_path)) == []


def test_model_description_has_units_descriptions_and_default_experiment(any_fmu_path, fmi_version):
    md = fmpy.read_model_description(str(any_fmu_path))
    assert md.fmiVersion == f"{fmi_version}.0"
    assert md.modelExchange is not None and md.coSimulation is not None
    # fmpy 0.3.32 reads FMI 2's attribute name also for FMI 3.0: check the XML itself
    with zipfile.ZipFile(any_fmu_path) as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
    attribute = "providesDirectionalDerivatives" if fmi_version == 3 else "providesDirectionalDerivative"
    for kind in ("ModelExchange", "CoSimulation"):
        assert root.find(kind).get(attribute) == "true", kind
    exp = md.defaultExperiment
    assert float(exp.tolerance) > 0 and float(exp.stepSize) == pytest.approx(1e-3)
    for v in md.modelVariables:
        assert v.description, v.name
        unit = v.unit or (v.declaredType.unit if v.declaredType else None)
        if v.name not in ("k1", "k2"):  # gear ratios are dimensionless
            assert unit, v.name
    params = {v.name for v in md.modelVariables if v.causality == "parameter"}
    assert set("Kp1 Kp2 Kv1 Kv2 Kt1 Kt2 k1 k2 JM1 JM2 m1 m2 l1 l2 lg1 lg2 D1 D2 mu1 mu2 "
               "tau_max1 tau_max2 v_fric q1_0 q2_0 qd1_0 qd2_0".split()) <= params


@pytest.fixture(scope="module")
def commands():
    return sine_commands(2.0)


def test_both_versions_have_the_same_variables(fmu_path, fmu2_path):
    """Names, value references, causalities, variabilities, units, descriptions, starts and
    bounds are one contract, whichever FMI version carries it; FMI 2.0 leaves the
    independent variable implicit (``time`` [s]: pycontrol.plant.fmu.description)."""
    def contract(path):
        md = fmpy.read_model_description(str(path))
        return {v.name: (v.valueReference, v.causality, v.variability, v.description, v.start, v.min,
                         v.unit or (v.declaredType.unit if v.declaredType else None)) for v in md.modelVariables}

    three, two = contract(fmu_path), contract(fmu2_path)
    assert three.pop("time") == (0, "independent", "continuous", "Simulation time", None, None, "s")
    assert three == two
    assert len(three) == 50


@pytest.mark.parametrize("set_name", list(PARAMETER_SETS))
def test_fmi2_matches_fmi3(fmu, fmu2, commands, set_name):
    """Same model core, same integrator: FMI 2.0 Co-Simulation against FMI 3.0's on the
    plant validation's 2 s sines within 1e-12 rad (measured: identical, 0.0), and Model
    Exchange through the CVODE driver alike."""
    t, u = commands
    params = PARAMETER_SETS[set_name]
    for interface in ("CoSimulation", "ModelExchange"):
        three = simulate(u, t=t, params=params, interface=interface, fmu=fmu)
        two = simulate(u, t=t, params=params, interface=interface, fmu=fmu2)
        diff = max(np.abs(two.q - three.q).max(), np.abs(two.tau - three.tau).max())
        print(f"[{set_name}] {interface}: max|FMI 2.0 - FMI 3.0| = {np.abs(two.q - three.q).max():.2e} rad "
              f"(q), {np.abs(two.tau - three.tau).max():.2e} N.m (tau)")
        assert diff <= 1e-12, interface


@functools.lru_cache(maxsize=None)
def references(set_name: str):
    """(CasADi reference run, NumPy oracle's q) of parameter set ``set_name`` under the
    2 s of sine commands: the same for both FMI versions, so computed once (4.4 s)."""
    t, u = sine_commands(2.0)
    params = PARAMETER_SETS[set_name]
    return reference_simulate(u, t=t, params=params), arm_oracle.simulate(arm_oracle.params(**params), t, u)


#: one worker runs both FMI versions of a set, so the references are computed once
@pytest.mark.xdist_group("plant references")
@pytest.mark.parametrize("set_name", list(PARAMETER_SETS))
def test_fmu_matches_reference_and_numpy_oracle(any_fmu, any_fmu_path, commands, set_name):
    t, u = commands
    params = PARAMETER_SETS[set_name]
    ref, oracle = references(set_name)
    # the two independent references agree far below the bound
    assert np.abs(ref.q - oracle).max() < Q_TOLERANCE / 10
    me = simulate(u, t=t, params=params, interface="ModelExchange", fmu=any_fmu)
    cs = simulate(u, t=t, params=params, interface="CoSimulation", fmu=any_fmu)
    signal = np.zeros(t.size, dtype=[("time", float), ("u1", float), ("u2", float)])
    signal["time"], signal["u1"], signal["u2"] = t, u[:, 0], u[:, 1]
    start = {k: v for k, v in params.items()}
    # fmpy's own Co-Simulation loop, default settings but for the 1 ms output interval
    # that fmpy would otherwise double to keep 1000 points over 2 s
    via_fmpy = fmpy.simulate_fmu(str(any_fmu_path), input=signal, start_values=start,
                                 stop_time=t[-1], output_interval=1e-3)
    q_fmpy = np.column_stack([via_fmpy["q1"], via_fmpy["q2"]])
    assert q_fmpy.shape == ref.q.shape
    for name, q in (("ME", me.q), ("CS", cs.q), ("fmpy CS", q_fmpy)):
        print(f"[{set_name}, FMI {any_fmu.description.fmiVersion}] {name}: max|q - reference| = {np.abs(q - ref.q).max():.2e}, "
              f"max|q - NumPy oracle| = {np.abs(q - oracle).max():.2e} rad")
        assert np.abs(q - ref.q).max() <= Q_TOLERANCE, name
        assert np.abs(q - oracle).max() <= Q_TOLERANCE, name
    # Co-Simulation measured against Model Exchange: two different integrators (embedded
    # Dormand-Prince/Rosenbrock vs CVODE BDF) at the default tolerance 1e-11 (measured ~1e-10)
    print(f"[{set_name}] max|q_CS - q_ME| = {np.abs(cs.q - me.q).max():.2e} rad")
    assert np.abs(cs.q - me.q).max() <= 1e-8


def test_large_step_saturates_at_tau_max_never_above(any_fmu):
    t = np.arange(0, 0.5005, 1e-3)
    u = np.tile([0.5, -0.5], (t.size, 1))
    for interface in ("ModelExchange", "CoSimulation"):
        r = simulate(u, t=t, interface=interface, fmu=any_fmu)
        tau_max = np.array([2.0, 1.0])
        assert np.all(np.abs(r.tau) <= tau_max), interface
        np.testing.assert_allclose(np.abs(r.tau[1:50]), np.tile(tau_max, (49, 1)), rtol=0, atol=0)


@pytest.mark.parametrize("interface", ["CoSimulation", "ModelExchange"])
def test_the_compiled_loop_is_the_fmpy_loop_to_the_bit(any_fmu, interface, commands):
    """Oracle: fmpy's own calls in a Python loop (``engine="fmpy"``) over the same holds,
    with big friction and a torque limit low enough to saturate (the FMU's switching
    paths); both FMI versions, both interfaces."""
    t, u = commands
    params = {**PARAMETER_SETS["big friction (D=8, mu=0.32)"], "tau_max1": 0.5, "tau_max2": 0.3}
    c = simulate(u, t=t, params=params, interface=interface, fmu=any_fmu)
    reference = simulate(u, t=t, params=params, interface=interface, fmu=any_fmu, engine="fmpy")
    assert np.abs(c.tau).max() >= 0.3  # saturated
    for key in ("q", "qd", "tau"):
        assert np.array_equal(getattr(c, key), getattr(reference, key)), key


def test_a_call_the_fmu_refuses_in_the_compiled_loop_is_an_error_naming_it_and_the_hold(fmu, commands):
    """A doStep that fails (status 3, fmi3Error) at the hold of t = 0.5 s, planted in the
    compiled loop's record: the loop stops there and the error names the call and the time."""
    import ctypes

    from pycontrol.errors import PlantError
    from pycontrol.plant.fmu_driver import _CompiledLoop

    t, u = commands
    step_type = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool,
                                 *(ctypes.c_void_p,) * 4)
    steps = []

    def refusing_step(_instance, time, _h, *_rest):
        steps.append(time)
        return 3 if time >= 0.5 - 1e-12 else 0

    planted = step_type(refusing_step)
    with fmu.instance("CoSimulation", u0=u[0]) as session:
        loop = _CompiledLoop(session, u, t, "CoSimulation")
        loop.record.do_step = ctypes.cast(planted, ctypes.c_void_p).value
        with pytest.raises(PlantError, match=r"the step \(doStep\) \(status 3\) in the hold at t = 0\.5 s"):
            loop.cs()
    assert len(steps) == 501  # the holds up to the refused one, none after


def test_an_fmu_handle_reused_after_a_refused_instance_gives_a_fresh_handles_results(any_fmu_path, commands):
    """The handle keeps the FMU's library loaded between instances; an instance the FMU
    refuses (a negative mass) unloads it. Oracle: a fresh handle's run."""
    from pycontrol.errors import PlantError
    from pycontrol.plant import Fmu

    t, u = (a[:201] for a in commands)
    with Fmu(any_fmu_path) as reused:
        first = simulate(u, t=t, interface="CoSimulation", fmu=reused)
        with pytest.raises(PlantError):
            simulate(u, t=t, params={"m1": -1.0}, interface="CoSimulation", fmu=reused)
        again = [simulate(u, t=t, interface=i, fmu=reused) for i in ("CoSimulation", "ModelExchange")]
    with Fmu(any_fmu_path) as fresh:
        oracle = [simulate(u, t=t, interface=i, fmu=fresh) for i in ("CoSimulation", "ModelExchange")]
    assert np.array_equal(first.q, oracle[0].q)
    for run, reference in zip(again, oracle):
        assert np.array_equal(run.q, reference.q) and np.array_equal(run.tau, reference.tau)


def test_a_solver_failure_in_the_compiled_model_exchange_loop_names_cvode_and_the_hold(fmu, commands):
    """A derivative call that fails (status 3) beyond t = 0.2001 s (inside the hold from
    0.2 s), planted in the compiled loop's record: CVODE's right-hand side fails, the loop
    stops at that hold and the error names CVODE and the interval."""
    import ctypes

    from pycontrol.errors import PlantError
    from pycontrol.plant.fmu_driver import _CompiledLoop, _HeldInputCVode

    t, u = (a[:401] for a in commands)
    time_type = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double)
    derivatives_type = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t)
    with fmu.instance("ModelExchange", u0=u[0]) as session:
        session.fmu.updateDiscreteStates()
        session.fmu.enterContinuousTimeMode()
        loop = _CompiledLoop(session, u, t, "ModelExchange")
        real_time = ctypes.cast(ctypes.c_void_p(loop.record.set_time), time_type)
        real_derivatives = ctypes.cast(ctypes.c_void_p(loop.record.get_derivatives), derivatives_type)
        clock = {"t": 0.0}

        def set_time(instance, time):  # the FMU's, remembering the time
            clock["t"] = time
            return real_time(instance, time)

        def failing(instance, dx, nx):
            return 3 if clock["t"] > 0.2001 else real_derivatives(instance, dx, nx)

        planted = time_type(set_time), derivatives_type(failing)
        loop.record.set_time, loop.record.get_derivatives = (ctypes.cast(f, ctypes.c_void_p).value for f in planted)
        solver = _HeldInputCVode(session.fmu, fmu, len(fmu.states), 1e-8, loop)
        try:
            with pytest.raises(PlantError, match=r"CVODE failed with flag -\d+ in \[0\.2, 0\.201\] s"):
                loop.me(solver)
        finally:
            solver.free()
