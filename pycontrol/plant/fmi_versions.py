"""The plant FMU of either FMI version through fmpy, with one set of calls.

:mod:`pycontrol.plant` drives FMI 3.0 and FMI 2.0 archives alike with FMI 3.0's call
names; what differs between the versions is kept here:

* fmpy's classes: ``FMU3Model``/``FMU3Slave`` or ``FMU2Model``/``FMU2Slave``;
* the logger callback (FMI 2.0's also gets the instance name) and FMI 2.0's callback
  structure;
* initialization: FMI 2.0's ``fmi2SetupExperiment`` carries the tolerance and start
  time that FMI 3.0 passes to ``fmi3EnterInitializationMode``;
* call names (``setReal``/``setFloat64``, ``newDiscreteStates``/``updateDiscreteStates``,
  ``getDerivatives``/``getContinuousStateDerivatives``) and the raw ctypes calls of the
  Co-Simulation loop (:func:`raw_cs_calls`).
"""

from __future__ import annotations

from typing import Callable


def open_fmu(description, unzip_dir: str, interface: str, log: Callable[[int, str], None],
             *, instance_name: str = "arm", logging_on: bool = False):
    """Load and instantiate the FMU: [`load_fmu`][pycontrol.plant.fmi_versions.load_fmu]
    then [`instantiate`][pycontrol.plant.fmi_versions.instantiate] (their parameters); an
    object with FMI 3.0 call names whose ``freeInstance`` also unloads the library. When
    instantiation fails, the error is fmpy's (the FMU logged why)."""
    loaded = load_fmu(description, unzip_dir, interface, instance_name=instance_name)
    try:
        return instantiate(loaded, log, logging_on=logging_on)
    except Exception:
        loaded.freeLibrary()
        raise


def load_fmu(description, unzip_dir: str, interface: str, *, instance_name: str = "arm"):
    """fmpy's object of the FMU's library for ``interface``: loaded, its functions bound
    (about 8 ms of fmpy's wrapping), not instantiated. Instantiate it with
    [`instantiate`][pycontrol.plant.fmi_versions.instantiate], as often as needed.

    Parameters
    ----------
    description : fmpy.model_description.ModelDescription
        fmpy's model description of the archive.
    unzip_dir : str
        Folder the archive was extracted to.
    interface : str
        ``"ModelExchange"`` or ``"CoSimulation"``.
    instance_name : str
        The name of its instances.
    """
    if interface not in ("ModelExchange", "CoSimulation"):
        raise ValueError(f"interface must be 'ModelExchange' or 'CoSimulation', not {interface!r}")
    kind = description.modelExchange if interface == "ModelExchange" else description.coSimulation
    kwargs = dict(guid=description.guid, unzipDirectory=unzip_dir, modelIdentifier=kind.modelIdentifier,
                  instanceName=instance_name)
    if description.fmiVersion.startswith("3"):
        from fmpy.fmi3 import FMU3Model, FMU3Slave

        return (FMU3Model if interface == "ModelExchange" else FMU3Slave)(**kwargs)
    if description.fmiVersion.startswith("2"):
        from fmpy.fmi2 import FMU2Model, FMU2Slave

        return (FMU2Model if interface == "ModelExchange" else FMU2Slave)(**kwargs)
    raise ValueError(f"FMI version {description.fmiVersion} is not supported (2.0 and 3.0 are)")


def instantiate(loaded, log: Callable[[int, str], None], *, logging_on: bool = False):
    """A new instance of a [`load_fmu`][pycontrol.plant.fmi_versions.load_fmu] object,
    with FMI 3.0 call names; free it with
    [`free_instance`][pycontrol.plant.fmi_versions.free_instance] to keep the library.

    Parameters
    ----------
    loaded : fmpy.fmi3.FMU3Model or fmpy.fmi3.FMU3Slave or fmpy.fmi2.FMU2Model or fmpy.fmi2.FMU2Slave
        The loaded library.
    log : callable
        Called with (status, message) for every message the FMU logs.
    logging_on : bool
        Whether the FMU logs its debug categories.
    """
    from fmpy.fmi2 import FMU2Model, FMU2Slave

    if isinstance(loaded, (FMU2Model, FMU2Slave)):
        return Fmi2AsFmi3(loaded, log, logging_on)
    from fmpy.fmi3 import fmi3LogMessageCallback

    callback = fmi3LogMessageCallback(lambda _env, status, _cat, message: log(status, message.decode()))
    loaded._pycontrol_logger = callback  # kept alive as long as the instance
    loaded.instantiate(loggingOn=logging_on, logMessage=callback)
    return loaded


def free_instance(fmu) -> None:
    """Free an instance of [`instantiate`][pycontrol.plant.fmi_versions.instantiate],
    keeping its library loaded (fmpy's ``freeInstance`` also unloads it)."""
    if isinstance(fmu, Fmi2AsFmi3):
        fmu.fmu.fmi2FreeInstance(fmu.fmu.component)
    else:
        fmu.fmi3FreeInstance(fmu.component)


class Fmi2AsFmi3:
    """An fmpy FMI 2.0 instance behind the FMI 3.0 call names pycontrol uses."""

    def __init__(self, fmu, log: Callable[[int, str], None], logging_on: bool):
        from fmpy import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

        self.fmu = fmu
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(
            lambda _env, _name, status, _cat, message: log(status, message.decode()))
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        fmu.instantiate(callbacks=self._callbacks, loggingOn=logging_on)

    @property
    def component(self):
        return self.fmu.component

    def enterInitializationMode(self, tolerance=None, startTime=0.0, stopTime=None):
        self.fmu.setupExperiment(tolerance=tolerance, startTime=startTime, stopTime=stopTime)
        self.fmu.enterInitializationMode()

    def exitInitializationMode(self):
        self.fmu.exitInitializationMode()

    def getFloat64(self, vr):
        return self.fmu.getReal(vr)

    def setFloat64(self, vr, values):
        self.fmu.setReal(vr, values)

    def doStep(self, currentCommunicationPoint, communicationStepSize):
        self.fmu.doStep(currentCommunicationPoint, communicationStepSize)

    def updateDiscreteStates(self):
        self.fmu.newDiscreteStates()

    def enterContinuousTimeMode(self):
        self.fmu.enterContinuousTimeMode()

    def setTime(self, time):
        self.fmu.setTime(time)

    def setContinuousStates(self, x, nx):
        self.fmu.setContinuousStates(x, nx)

    def getContinuousStates(self, x, nx):
        self.fmu.getContinuousStates(x, nx)

    def getContinuousStateDerivatives(self, dx, nx):
        self.fmu.getDerivatives(dx, nx)

    def getDirectionalDerivative(self, unknowns, knowns, seed):
        return self.fmu.getDirectionalDerivative(unknowns, knowns, seed)

    def terminate(self):
        self.fmu.terminate()

    def reset(self):
        self.fmu.reset()

    def freeInstance(self):
        self.fmu.freeInstance()


def raw_cs_calls(fmu, n_inputs: int, n_outputs: int):
    """Preallocated ctypes calls of the Co-Simulation loop, for either version.

    Returns ``(u_refs, u_buf, y_refs, y_buf, set_inputs, get_outputs, do_step)``: fill the
    reference arrays and ``u_buf``, then ``set_inputs()``, ``get_outputs()`` (into
    ``y_buf``) and ``do_step(t, h)`` each make one FMI call (fmpy raises on an error status).
    """
    import ctypes

    if isinstance(fmu, Fmi2AsFmi3):
        from fmpy.fmi2 import fmi2Real, fmi2True, fmi2ValueReference

        raw = fmu.fmu
        u_refs, y_refs = (fmi2ValueReference * n_inputs)(), (fmi2ValueReference * n_outputs)()
        u_buf, y_buf = (fmi2Real * n_inputs)(), (fmi2Real * n_outputs)()
        return (u_refs, u_buf, y_refs, y_buf,
                lambda: raw.fmi2SetReal(raw.component, u_refs, n_inputs, u_buf),
                lambda: raw.fmi2GetReal(raw.component, y_refs, n_outputs, y_buf),
                lambda t, h: raw.fmi2DoStep(raw.component, t, h, fmi2True))
    from fmpy.fmi3 import fmi3Boolean, fmi3Float64, fmi3ValueReference

    u_refs, y_refs = (fmi3ValueReference * n_inputs)(), (fmi3ValueReference * n_outputs)()
    u_buf, y_buf = (fmi3Float64 * n_inputs)(), (fmi3Float64 * n_outputs)()
    flags = [fmi3Boolean() for _ in range(3)]
    last = fmi3Float64()
    refs = [ctypes.byref(f) for f in flags] + [ctypes.byref(last)]
    return (u_refs, u_buf, y_refs, y_buf,
            lambda: fmu.fmi3SetFloat64(fmu.component, u_refs, n_inputs, u_buf, n_inputs),
            lambda: fmu.fmi3GetFloat64(fmu.component, y_refs, n_outputs, y_buf, n_outputs),
            lambda t, h: fmu.fmi3DoStep(fmu.component, t, h, fmi3Boolean(True), *refs))


#: The FMI functions the compiled held-command loops call (``pycontrol/plant/drive_loop.c``),
#: by role: FMI 3.0 name, FMI 2.0 name.
LOOP_FUNCTIONS = {
    "set_real": ("fmi3SetFloat64", "fmi2SetReal"),
    "get_real": ("fmi3GetFloat64", "fmi2GetReal"),
    "do_step": ("fmi3DoStep", "fmi2DoStep"),
    "set_time": ("fmi3SetTime", "fmi2SetTime"),
    "set_states": ("fmi3SetContinuousStates", "fmi2SetContinuousStates"),
    "get_states": ("fmi3GetContinuousStates", "fmi2GetContinuousStates"),
    "get_derivatives": ("fmi3GetContinuousStateDerivatives", "fmi2GetDerivatives"),
    "get_directional": ("fmi3GetDirectionalDerivative", "fmi2GetDirectionalDerivative"),
}
CS_ROLES = ("set_real", "get_real", "do_step")
ME_ROLES = ("set_real", "get_real", "set_time", "set_states", "get_states", "get_derivatives", "get_directional")


def loop_entry_points(fmu, roles) -> tuple[bool, dict[str, int]]:
    """The addresses of the FMU library's functions for the compiled loops.

    Parameters
    ----------
    fmu : Fmi2AsFmi3 or fmpy.fmi3.FMU3Model or fmpy.fmi3.FMU3Slave
        An instance from [`open_fmu`][pycontrol.plant.fmi_versions.open_fmu].
    roles : sequence of str
        Keys of ``LOOP_FUNCTIONS``.

    Returns
    -------
    tuple of (bool, dict of str to int)
        Whether the calls are FMI 3.0's, and role -> function address.
    """
    import ctypes

    fmi3 = not isinstance(fmu, Fmi2AsFmi3)
    dll = fmu.dll if fmi3 else fmu.fmu.dll
    return fmi3, {role: ctypes.cast(getattr(dll, LOOP_FUNCTIONS[role][0 if fmi3 else 1]), ctypes.c_void_p).value
                  for role in roles}
