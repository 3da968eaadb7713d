"""Bad input gets a clear error and nothing crashes or leaks (issues 2 and 12), on the
FMI 3.0 and the FMI 2.0 archive (``any_fmu``) but for the valgrind harness (FMI 3.0; the
fuzz test, tests/test_fmu_fuzz.py, covers both versions under the sanitizers).

* Non-finite inputs: ``fmi3Error`` with a logged message naming the input, through raw
  fmpy calls (ME and CS) and through ``pycontrol.plant.simulate`` (``PlantError``).
* Non-physical parameters (masses, lengths, gains, torque limits, ``v_fric`` <= 0; friction
  below its ``min``) refused at ``fmi3ExitInitializationMode`` with a message naming the
  parameter, through raw fmpy calls and through ``pycontrol.plant`` (``PlantError``).
* Calls out of the FMI call sequence: an error status with a logged message naming the
  function and the mode, the instance left as it was; non-finite derivatives (states set
  out of range) refused in Model Exchange.
* 1000 instantiate/initialize/step/free cycles (good and refused) under valgrind memcheck
  from a C harness that dlopens the FMU binary: no definitely or indirectly lost bytes, no
  memory errors. And the CVODE driver frees its SUNDIALS objects: the resident set stays flat
  over 1500 ``simulate`` calls.
"""

import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from pycontrol.errors import PlantError
from pycontrol.plant.fmi_versions import open_fmu
from pycontrol.plant.fmu.build import fmi_headers_dir, host_platform
from pycontrol.plant import reference_simulate, simulate
from tools import missing

#: Parameters that must be > 0, each with the values that must be refused.
POSITIVE = ["m1", "m2", "l1", "l2", "Kp1", "Kp2", "Kv1", "Kv2", "Kt1", "Kt2", "k1", "k2",
            "tau_max1", "tau_max2", "v_fric", "v_st"]


class RawFmu:
    """The FMU through fmpy's thin wrappers (FMI 3.0 call names for either version), with
    every logged message kept."""

    def __init__(self, fmu, interface: str):
        self.messages: list[tuple[int, str]] = []
        self.fmu = open_fmu(fmu.description, fmu._dir, interface,
                            lambda status, message: self.messages.append((status, message)), instance_name="raw")
        self.vr = fmu.vr

    def set(self, **values):
        self.fmu.setFloat64([self.vr[k] for k in values], list(values.values()))

    def errors(self) -> list[str]:
        return [m for status, m in self.messages if status >= 3]  # fmi2Error = fmi3Error = 3

    def free(self):
        self.fmu.freeInstance()


@pytest.mark.parametrize("interface", ["ModelExchange", "CoSimulation"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_refused_with_a_logged_message_raw(any_fmu, interface, value):
    raw = RawFmu(any_fmu, interface)
    try:
        raw.fmu.enterInitializationMode()
        raw.fmu.exitInitializationMode()
        if interface == "ModelExchange":
            raw.fmu.enterContinuousTimeMode()
        else:
            raw.fmu.doStep(0.0, 1e-3)
        with pytest.raises(FMICallException, match=r"status 3 \(error\)"):  # fmi3Error
            raw.set(u2=value)
        assert raw.errors() and "input u2" in raw.errors()[-1] and "not finite" in raw.errors()[-1]
        assert raw.fmu.getFloat64([raw.vr["u2"]])[0] == 0.0  # the refused value was not taken
        if interface == "CoSimulation":  # the instance is still usable
            raw.fmu.doStep(1e-3, 1e-3)
    finally:
        raw.free()


@pytest.mark.parametrize("interface", ["ModelExchange", "CoSimulation"])
def test_non_finite_input_raises_plant_error(any_fmu, interface):
    fmu = any_fmu
    t = np.arange(0, 0.0105, 1e-3)
    u = np.zeros((t.size, 2))
    u[5, 0] = np.nan
    with pytest.raises(PlantError, match=r"input u1 = nan is not finite at t = 0.005 s"):
        simulate(u, t=t, interface=interface, fmu=fmu)
    u[5, 0], u[0, 1] = 0.0, np.inf
    with pytest.raises(PlantError, match=r"input u2 = inf is not finite"):
        simulate(u, t=t, interface=interface, fmu=fmu)


def _bad_values(name):
    return [0.0, -1.0] if name in POSITIVE else [-1e-3]


BAD_PARAMETERS = [(n, v) for n in POSITIVE + ["D1", "D2", "mu1", "mu2", "mu_s1", "JM1", "lg2"]
                  for v in _bad_values(n)]


@pytest.mark.parametrize("name, value", BAD_PARAMETERS)
def test_non_physical_parameter_is_refused_at_initialization_raw(any_fmu, name, value):
    raw = RawFmu(any_fmu, "CoSimulation")
    try:
        raw.set(**{name: value})  # accepted while instantiated ...
        raw.fmu.enterInitializationMode()
        with pytest.raises(FMICallException, match=r"status 3 \(error\)"):  # fmi3Error
            raw.fmu.exitInitializationMode()  # ... refused when initialization ends
        assert len(raw.errors()) == 1
        assert raw.errors()[0].startswith(f"parameter {name} = {value:g} ")
        assert ("must be > 0" if name in POSITIVE else "below its minimum 0") in raw.errors()[0]
    finally:
        raw.free()


@pytest.mark.parametrize("interface", ["ModelExchange", "CoSimulation"])
@pytest.mark.parametrize("name, value", [("m2", 0.0), ("l1", -0.25), ("Kv1", 0.0), ("tau_max2", -1.0),
                                         ("v_fric", 0.0), ("mu1", -0.1), ("Kt2", math.nan)])
def test_non_physical_parameter_raises_plant_error(any_fmu, interface, name, value):
    fmu = any_fmu
    t = np.arange(0, 0.0105, 1e-3)
    expected = ("is not finite" if math.isnan(value)
                else "is below its minimum" if name == "mu1" else "must be > 0")
    with pytest.raises(PlantError, match=rf"parameter {name} = {value:g} {expected}"):
        simulate(np.zeros((t.size, 2)), t=t, params={name: value}, interface=interface, fmu=fmu)


def test_all_bad_parameters_are_reported_at_once(any_fmu):
    raw = RawFmu(any_fmu, "ModelExchange")
    try:
        raw.set(m1=-1.0, v_fric=0.0, tau_max2=0.0)
        raw.fmu.enterInitializationMode()
        with pytest.raises(FMICallException):
            raw.fmu.exitInitializationMode()
        named = sorted(m.split()[1] for m in raw.errors())
        assert named == ["m1", "tau_max2", "v_fric"]
    finally:
        raw.free()


def test_tunable_parameter_change_is_checked_and_fixed_ones_refused(any_fmu):
    raw = RawFmu(any_fmu, "CoSimulation")
    try:
        raw.fmu.enterInitializationMode()
        raw.fmu.exitInitializationMode()
        raw.fmu.doStep(0.0, 1e-3)
        with pytest.raises(FMICallException):
            raw.set(m2=-2.0)
        assert "parameter m2 = -2 must be > 0" in raw.errors()[-1]
        assert raw.fmu.getFloat64([raw.vr["m2"]])[0] == pytest.approx(2.19)
        with pytest.raises(FMICallException):
            raw.set(q1_0=0.3)
        assert "q1_0 is fixed" in raw.errors()[-1]
        raw.set(D1=8.0)  # a valid tunable change is taken
        raw.fmu.doStep(1e-3, 1e-3)
    finally:
        raw.free()


def _refused(raw, call, *args) -> str:
    """Run a call that must be refused: fmpy raises on the error status; returns the message."""
    before = len(raw.errors())
    with pytest.raises(FMICallException, match=r"status 3 \(error\)"):
        call(*args)
    assert len(raw.errors()) == before + 1, raw.messages
    return raw.errors()[-1]


def test_calls_out_of_sequence_are_refused_with_a_logged_message(any_fmu, fmi_version):
    """The call-sequence state machine of the model core, through both front ends: each
    refused call returns an error status, logs a message naming the function and the mode,
    and leaves the instance where it was (the proper sequence then works)."""
    prefix = f"fmi{fmi_version}"
    raw = RawFmu(any_fmu, "CoSimulation")
    try:
        message = _refused(raw, raw.fmu.doStep, 0.0, 1e-3)
        assert message == f"{prefix}DoStep: not allowed when the instance is instantiated"
        message = _refused(raw, raw.fmu.exitInitializationMode)
        assert message == f"{prefix}ExitInitializationMode: not allowed when the instance is instantiated"
        message = _refused(raw, raw.fmu.getFloat64, [raw.vr["q1"]])
        assert message.startswith(f"{prefix}Get")  # fmi3GetFloat64 / fmi2GetReal
        raw.fmu.enterInitializationMode()
        raw.fmu.exitInitializationMode()
        assert "not allowed when the instance is step mode" in _refused(raw, raw.fmu.exitInitializationMode)
        raw.fmu.doStep(0.0, 1e-3)  # still in step mode after the refusals
        raw.fmu.terminate()
        assert "terminated" in _refused(raw, raw.fmu.doStep, 1e-3, 1e-3)
        assert "terminated" in _refused(raw, raw.fmu.setFloat64, [raw.vr["u1"]], [0.1])
        raw.fmu.reset()
        raw.fmu.enterInitializationMode()
        raw.fmu.exitInitializationMode()
        raw.fmu.doStep(0.0, 1e-3)
        print(f"FMI {fmi_version}.0 refusals: " + " | ".join(raw.errors()))
    finally:
        raw.free()


def test_steps_past_stop_time_are_refused(any_fmu):
    raw = RawFmu(any_fmu, "CoSimulation")
    try:
        raw.fmu.enterInitializationMode(startTime=0.0, stopTime=2e-3)
        raw.fmu.exitInitializationMode()
        raw.fmu.doStep(0.0, 1e-3)
        raw.fmu.doStep(1e-3, 1e-3)
        assert "goes past stopTime" in _refused(raw, raw.fmu.doStep, 2e-3, 1e-3)
    finally:
        raw.free()


def test_non_finite_derivatives_are_refused_in_model_exchange(any_fmu):
    """States set far out of range make the derivatives overflow: refused with a message
    naming the derivative and the point, not returned as inf/nan to the integrator."""
    import ctypes

    raw = RawFmu(any_fmu, "ModelExchange")
    try:
        raw.fmu.enterInitializationMode()
        raw.fmu.exitInitializationMode()
        raw.fmu.enterContinuousTimeMode()
        raw.fmu.setContinuousStates((ctypes.c_double * 4)(0.1, 0.2, 1e300, -1e300), 4)
        out = (ctypes.c_double * 4)()
        message = _refused(raw, raw.fmu.getContinuousStateDerivatives, out, 4)
        assert re.match(r"derivative der\(arm\.qd\d\) = -?(inf|nan) is not finite at t = 0 s \(arm.q1 = 0.1", message), \
            message
        raw.fmu.setContinuousStates((ctypes.c_double * 4)(0.1, 0.2, 0.0, 0.0), 4)
        raw.fmu.getContinuousStateDerivatives(out, 4)  # back in range: evaluated
        assert np.all(np.isfinite(np.ctypeslib.as_array(out)))
    finally:
        raw.free()


def test_unknown_parameter_and_bad_grid_raise_plant_error(fmu):
    t = np.arange(0, 0.0105, 1e-3)
    with pytest.raises(PlantError, match="unknown FMU parameter"):
        simulate(np.zeros((t.size, 2)), t=t, params={"mass1": 1.0}, fmu=fmu)
    with pytest.raises(PlantError, match="strictly increasing"):
        simulate(np.zeros((t.size, 2)), t=t[::-1], fmu=fmu)
    with pytest.raises(PlantError, match=r"u must have shape \(11, 2\)"):
        simulate(np.zeros((t.size, 3)), t=t, fmu=fmu)
    with pytest.raises(PlantError, match="unknown parameter 'mass1'"):
        reference_simulate(np.zeros((t.size, 2)), t=t, params={"mass1": 1.0})


def test_tiny_communication_steps_are_integrated(fmu):
    """Importers that round communication points (fmi-sim) ask for steps of 1e-18 s: these
    must be taken, and must not shrink the steps that follow."""
    t = np.array([0.0, 1e-3, 1e-3 + 1e-18, 2e-3, 0.1])
    u = np.array([[0.01, -0.01]] * t.size)
    r = simulate(u, t=t, interface="CoSimulation", fmu=fmu)
    ref = reference_simulate(u[[0, 4]], t=t[[0, 4]])
    assert np.abs(r.q[-1] - ref.q[-1]).max() < 1e-9


HARNESS = r"""
/* 1000 cycles of the FMU's life through its C API, good and refused, for valgrind. */
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "fmi3FunctionTypes.h"

static int n_errors;
static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String msg) {
    (void)env; (void)category; (void)msg;
    if (status >= fmi3Error) n_errors++;
}
#define LOAD(f) fmi3##f##TYPE* f = (fmi3##f##TYPE*)dlsym(lib, "fmi3" #f); \
    if (f == NULL) { fprintf(stderr, "fmi3%s missing\n", #f); return 2; }
#define OK(call) if ((call) != fmi3OK) { fprintf(stderr, "%s failed in cycle %d\n", #call, i); return 1; }

int main(int argc, char** argv) {
    const char* token = argv[2];
    const fmi3ValueReference vr_u1 = (fmi3ValueReference)atoi(argv[3]);
    const fmi3ValueReference vr_m1 = (fmi3ValueReference)atoi(argv[4]);
    const fmi3ValueReference vr_q1 = (fmi3ValueReference)atoi(argv[5]);
    const int cycles = atoi(argv[6]);
    int i, k, expected_errors = 0;
    void* lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) { fprintf(stderr, "%s\n", dlerror()); return 2; }
    {
        LOAD(InstantiateModelExchange) LOAD(InstantiateCoSimulation) LOAD(FreeInstance)
        LOAD(EnterInitializationMode) LOAD(ExitInitializationMode) LOAD(SetFloat64) LOAD(GetFloat64)
        LOAD(DoStep) LOAD(Terminate) LOAD(GetFMUState) LOAD(FreeFMUState) LOAD(EnterContinuousTimeMode)
        LOAD(GetContinuousStateDerivatives) LOAD(Reset)
        for (i = 0; i < cycles; i++) {
            const double u = 0.05 * (1 + i % 7), m1 = 2.0 + (i % 3), bad = -1.0, nan_ = NAN;
            double q = 0, dx[4];
            fmi3Boolean event, terminate, early;
            fmi3Float64 last;
            fmi3FMUState state = NULL;
            fmi3Instance cs = InstantiateCoSimulation("cs", token, NULL, 0, 0, 0, 0, NULL, 0, NULL,
                                                      logger, NULL);
            fmi3Instance me = InstantiateModelExchange("me", token, NULL, 0, 0, NULL, logger);
            fmi3Instance refused = InstantiateCoSimulation("bad", token, NULL, 0, 0, 0, 0, NULL, 0, NULL,
                                                           logger, NULL);
            if (cs == NULL || me == NULL || refused == NULL) {
                fprintf(stderr, "instantiate failed\n");
                return 1;
            }
            if (InstantiateModelExchange("token", "{wrong}", NULL, 0, 0, NULL, logger) != NULL) return 1;
            expected_errors++;
            /* a good Co-Simulation run, with a saved and freed FMU state */
            OK(SetFloat64(cs, &vr_m1, 1, &m1, 1))
            OK(SetFloat64(cs, &vr_u1, 1, &u, 1))
            OK(EnterInitializationMode(cs, fmi3True, 1e-8, 0.0, fmi3False, 0.0))
            OK(ExitInitializationMode(cs))
            for (k = 0; k < 5; k++)
                OK(DoStep(cs, k * 1e-3, 1e-3, fmi3True, &event, &terminate, &early, &last))
            OK(GetFloat64(cs, &vr_q1, 1, &q, 1))
            OK(GetFMUState(cs, &state))
            OK(FreeFMUState(cs, &state))
            if (SetFloat64(cs, &vr_u1, 1, &nan_, 1) != fmi3Error) return 1;
            expected_errors++;
            OK(Terminate(cs))
            OK(Reset(cs))
            FreeInstance(cs);
            /* a good Model Exchange initialization and derivative evaluation */
            OK(EnterInitializationMode(me, fmi3False, 0.0, 0.0, fmi3False, 0.0))
            OK(ExitInitializationMode(me))
            OK(EnterContinuousTimeMode(me))
            OK(GetContinuousStateDerivatives(me, dx, 4))
            OK(Terminate(me))
            FreeInstance(me);
            /* a refused initialization, freed without terminating */
            OK(SetFloat64(refused, &vr_m1, 1, &bad, 1))
            OK(EnterInitializationMode(refused, fmi3False, 0.0, 0.0, fmi3False, 0.0))
            if (ExitInitializationMode(refused) != fmi3Error) return 1;
            expected_errors++;
            FreeInstance(refused);
            if (!(q > 0) || !isfinite(dx[3])) { fprintf(stderr, "bad values in cycle %d\n", i); return 1; }
        }
    }
    dlclose(lib);
    printf("cycles %d errors %d expected %d\n", cycles, n_errors, expected_errors);
    return n_errors == expected_errors ? 0 : 1;
}
"""


@pytest.mark.slow
def test_1000_instantiate_free_cycles_leak_nothing_under_valgrind(fmu, tmp_path):
    valgrind, cc = shutil.which("valgrind"), shutil.which("cc")
    if valgrind is None or cc is None:
        missing("valgrind and a C compiler are needed")
    source = tmp_path / "cycles.c"
    source.write_text(HARNESS)
    exe = tmp_path / "cycles"
    subprocess.run([cc, "-std=c99", "-O1", "-g", "-Wall", "-Werror", f"-I{fmi_headers_dir()}", str(source),
                    "-o", str(exe), "-ldl", "-lm"], check=True, capture_output=True, text=True)
    binary = Path(fmu._dir, "binaries", host_platform().name, "ServoArm.so")  # not the aarch64-linux one beside it
    md = fmpy.read_model_description(str(fmu.path))
    args = [str(binary), md.guid, str(fmu.vr["u1"]), str(fmu.vr["m1"]), str(fmu.vr["q1"]), "1000"]
    proc = subprocess.run([valgrind, "--tool=memcheck", "--leak-check=full", "--show-leak-kinds=all",
                           "--errors-for-leak-kinds=definite,indirect", "--error-exitcode=99",
                           str(exe), *args], capture_output=True, text=True, timeout=900)
    report = proc.stderr
    summary = [line.split("== ")[-1].strip() for line in report.splitlines()
               if "lost:" in line or "ERROR SUMMARY" in line or "heap blocks" in line]
    print(proc.stdout.strip(), "|", " | ".join(summary))
    assert proc.returncode == 0, report[-3000:]
    assert "cycles 1000 errors 3000 expected 3000" in proc.stdout
    assert "ERROR SUMMARY: 0 errors" in report
    no_leak = ("All heap blocks were freed" in report
               or ("definitely lost: 0 bytes" in report and "indirectly lost: 0 bytes" in report))
    assert no_leak, report[-3000:]


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="needs /proc (Linux)")
def test_cvode_driver_frees_its_objects(fmu):
    """1500 Model Exchange runs (CVODE memory, vectors, matrix, linear solver, context made and
    freed in each): the resident set grows by less than 2 MB after warm-up. Not freeing them
    leaks ~14 kB a run here, 19 MB over the 1500 runs (measured with the frees removed; with
    them, 0.2 MB). Measured in a fresh process: a test worker's heap, after hundreds of other
    tests, grows and shrinks by about that much on its own."""
    import sys

    script = """
import os, sys
import numpy as np
from pycontrol.plant import Fmu, simulate

def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

t = np.array([0.0, 1e-3, 2e-3])
u = np.full((3, 2), 0.01)
with Fmu(sys.argv[1]) as fmu:
    for _ in range(100):
        simulate(u, t=t, fmu=fmu, interface="ModelExchange")
    before = rss()
    for _ in range(1500):
        simulate(u, t=t, fmu=fmu, interface="ModelExchange")
    print(rss() - before)
"""
    proc = subprocess.run([sys.executable, "-c", script, str(fmu.path)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    growth = int(proc.stdout.strip().splitlines()[-1])
    print(f"RSS growth over 1500 ME runs: {growth / 2 ** 20:.2f} MB")
    assert growth < 2 * 2 ** 20
