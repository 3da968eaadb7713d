"""Load and simulate the plant FMU (FMI 3.0 or 2.0) under held commands: the :class:`Fmu`
handle, :func:`simulate`, and the CVODE driver (SUNDIALS through fmpy's ctypes bindings)
of its Model Exchange interface.

The input semantics and the result are those of :mod:`pycontrol.plant.result`:

* ``simulate(..., interface="ModelExchange")``: the FMU's Model Exchange interface
  driven by CVODE (BDF, the FMU's directional derivatives as Jacobian), restarted at
  every hold boundary with a stop time there, so no step crosses a command change.
  (fmpy's own ME loop does not: it lets CVODE run past the points where inputs change.)
* ``simulate(..., interface="CoSimulation")``: the FMU's own embedded integrator, one
  ``fmi3DoStep`` (``fmi2DoStep``) per hold period.

The loop over the holds runs in C by default (``engine="c"``: ``drive_loop.c``, compiled
once per cache folder by [`shared_library`][pycontrol.kernels.shared_library]): fmpy
loads, instantiates and initializes the FMU and creates CVODE; the C loop then makes
the same FMI and CVODE calls, with the same arguments and in the same order, as the
Python loop kept as the reference (``engine="fmpy"``), so both give the same results to
the bit at a fraction of the interpreter's cost per hold.
"""

from __future__ import annotations

import ctypes
import shutil
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pycontrol.errors import PlantError
from pycontrol.plant.fmu_cache import default_fmu
from pycontrol.plant.result import INPUTS, SIGNALS, PlantResult, check_grid, from_rows

#: How the holds are looped over: ``"c"`` (compiled, the default) or ``"fmpy"`` (the Python
#: loop through fmpy's calls, the reference).
ENGINES = ("c", "fmpy")


class Fmu:
    """An extracted plant FMU (FMI 3.0 or 2.0): model description, value references, a loader.

    Use as a context manager or call :meth:`close` to delete the extracted files.
    """

    def __init__(self, path: str | Path | None = None):
        from fmpy import extract, read_model_description

        self.path = default_fmu() if path is None else Path(path)
        if not self.path.is_file():
            raise PlantError(f"{self.path}: no such FMU file (`pycontrol build-fmu --out {self.path}` builds one)")
        try:
            self.description = read_model_description(str(self.path))
        except Exception as exc:  # fmpy raises bare Exceptions on bad archives
            raise PlantError(f"{self.path}: not a readable FMU: {exc}") from exc
        self._dir = extract(str(self.path))
        from pycontrol.plant.fmu.description import recorded_source

        #: the Modelica source its modelDescription records (package, model, sha256), or
        #: None for an FMU built elsewhere
        self.source = recorded_source((Path(self._dir) / "modelDescription.xml").read_bytes())
        self.vr = {v.name: v.valueReference for v in self.description.modelVariables}
        self.parameters = {v.name: float(v.start) for v in self.description.modelVariables
                           if v.causality == "parameter"}
        variables = self.description.modelVariables
        self.states = [v.name for v in variables
                       if v.derivative is None and any(d.derivative is v for d in variables)]
        self.derivatives = [d.name for d in self.description.modelVariables if d.derivative is not None]
        self.outputs = [v.name for v in self.description.modelVariables if v.causality == "output"]
        self._digest = None
        #: interface -> fmpy's loaded library, instantiated anew by every instance()
        self._loaded: dict[str, object] = {}

    @property
    def digest(self) -> str:
        """SHA-256 (hex) of the FMU archive's bytes."""
        if self._digest is None:
            from pycontrol.cache import file_digest

            self._digest = file_digest(self.path)
        return self._digest


    def close(self) -> None:
        """Unload the FMU's libraries and delete the extracted files."""
        for loaded in self._loaded.values():
            loaded.freeLibrary()
        self._loaded.clear()
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def check_params(self, params: dict[str, float] | None) -> dict[str, float]:
        """Reject unknown parameter names (the FMU itself checks the values)."""
        params = dict(params or {})
        unknown = sorted(set(params) - set(self.parameters))
        if unknown:
            raise PlantError(f"unknown FMU parameter(s) {unknown}; known: {sorted(self.parameters)}")
        return {k: float(v) for k, v in params.items()}

    @contextmanager
    def instance(self, interface: str, params: dict[str, float] | None = None, *,
                 tolerance: float | None = None, start_time: float = 0.0,
                 u0=(0.0, 0.0)):
        """An initialized FMU instance (fmpy object with FMI 3.0 call names, see
        [`instantiate`][pycontrol.plant.fmi_versions.instantiate]), freed on exit. The
        FMU's library stays loaded for the next instance (fmpy's loading and wrapping of its
        functions cost more than a short simulation), unloaded by
        [`close`][pycontrol.plant.fmu_driver.Fmu.close], or at once after an instance
        that failed.

        Every refused call raises [`PlantError`][pycontrol.errors.PlantError] with the
        FMU's logged message.
        """
        from fmpy.fmi1 import FMICallException

        from pycontrol.plant.fmi_versions import free_instance, instantiate, load_fmu

        params = self.check_params(params)
        messages: list[str] = []

        def log(status, message):
            if status >= 2:  # discard, error, fatal
                messages.append(message)

        if interface not in ("ModelExchange", "CoSimulation"):
            raise PlantError(f"interface must be 'ModelExchange' or 'CoSimulation', not {interface!r}")
        loaded = self._loaded.pop(interface, None)
        try:
            if loaded is None:
                loaded = load_fmu(self.description, self._dir, interface)
            fmu = instantiate(loaded, log)
        except Exception as exc:
            if loaded is not None:
                loaded.freeLibrary()
            raise PlantError("; ".join(messages) or f"cannot instantiate the FMU: {exc}") from exc
        clean = False
        try:
            try:
                if params:
                    fmu.setFloat64([self.vr[k] for k in params], list(params.values()))
                fmu.setFloat64([self.vr[n] for n in INPUTS], [float(v) for v in u0])
                default_tolerance = float(self.description.defaultExperiment.tolerance)
                fmu.enterInitializationMode(
                    tolerance=tolerance if tolerance is not None else default_tolerance, startTime=start_time)
                fmu.exitInitializationMode()
                yield _Session(fmu, self, messages)
                clean = True
            except FMICallException as exc:
                raise PlantError("; ".join(messages) or str(exc)) from None
        finally:
            try:
                fmu.terminate()
            except Exception:  # an instance in error state may refuse; freeing still works
                pass
            free_instance(fmu)
            if clean and interface not in self._loaded:
                self._loaded[interface] = loaded
            else:
                loaded.freeLibrary()


@dataclass
class _Session:
    fmu: object
    owner: Fmu
    messages: list

    def get(self, names) -> np.ndarray:
        return np.array(self.fmu.getFloat64([self.owner.vr[n] for n in names]))

    def set(self, names, values) -> None:
        self.fmu.setFloat64([self.owner.vr[n] for n in names], [float(v) for v in values])



def simulate(u, *, t, params: dict[str, float] | None = None,
             interface: str = "ModelExchange", tolerance: float | None = None,
             fmu: Fmu | str | Path | None = None, engine: str = "c") -> PlantResult:
    """Simulate the plant FMU under the held commands ``u``.

    Parameters
    ----------
    u : (N, 2) [rad], joint position commands, ``u[k]`` held over ``[t[k], t[k+1])``.
    t : (N,) [s], strictly increasing sample times; the first is the start time.
    params : FMU parameter overrides (names of the FMU contract), SI units.
    interface : ``"ModelExchange"`` (CVODE driver, exact holds) or ``"CoSimulation"``
        (the FMU's embedded integrator: Dormand-Prince 5(4), Rosenbrock 2(3) while stiff).
    tolerance : relative tolerance; default the FMU's default experiment tolerance.
    fmu : an open :class:`Fmu`, or a path; default ``fmus/ServoArm.fmu`` (built if missing).
    engine : ``"c"`` (the compiled loop) or ``"fmpy"`` (the Python loop): the same results
        to the bit (see the module docstring).
    """
    u, t = check_grid(u, t)
    if engine not in ENGINES:
        raise PlantError(f"engine must be one of {ENGINES}, not {engine!r}")
    owner = fmu if isinstance(fmu, Fmu) else Fmu(fmu)
    try:
        with owner.instance(interface, params, tolerance=tolerance, start_time=t[0], u0=u[0]) as s:
            if interface == "CoSimulation":
                rows = _run_cs(s, u, t) if engine == "fmpy" else _CompiledLoop(s, u, t, "CoSimulation").cs()
            else:
                rows = _run_me(s, u, t, tolerance if tolerance is not None
                               else float(owner.description.defaultExperiment.tolerance), engine)
    finally:
        if owner is not fmu:
            owner.close()
    return from_rows(t, u, rows, f"fmu:{interface}", params)


def _run_cs(s: _Session, u: np.ndarray, t: np.ndarray) -> np.ndarray:
    """One fmi3DoStep (fmi2DoStep) per hold. The FMI calls take preallocated ctypes arrays:
    the per-step cost is then the FMU's integration plus three ctypes calls, not list
    conversions."""
    from pycontrol.plant.fmi_versions import raw_cs_calls

    vr = s.owner.vr
    u_refs, u_buf, y_refs, y_buf, set_inputs, get_outputs, do_step = raw_cs_calls(s.fmu, 2, len(SIGNALS))
    u_refs[:] = [vr[n] for n in INPUTS]
    y_refs[:] = [vr[n] for n in SIGNALS]
    rows = np.empty((t.size, len(SIGNALS)))
    for k in range(t.size):
        u_buf[0], u_buf[1] = u[k]
        set_inputs()
        get_outputs()
        rows[k] = np.ctypeslib.as_array(y_buf)
        if k + 1 < t.size:
            do_step(t[k], t[k + 1] - t[k])
    return rows


def _run_me(s: _Session, u: np.ndarray, t: np.ndarray, rtol: float, engine: str) -> np.ndarray:
    fmu = s.fmu
    fmu.updateDiscreteStates()
    fmu.enterContinuousTimeMode()
    nx = len(s.owner.states)
    loop = _CompiledLoop(s, u, t, "ModelExchange") if engine == "c" else None
    solver = _HeldInputCVode(fmu, s.owner, nx, rtol, loop)
    rows = np.empty((t.size, len(SIGNALS)))
    try:
        if loop is not None:
            return loop.me(solver)
        for k in range(t.size):
            s.set(INPUTS, u[k])
            fmu.setTime(t[k])
            rows[k] = s.get(SIGNALS)
            if k + 1 < t.size:
                solver.advance(t[k], t[k + 1])
                if s.messages:
                    raise PlantError("; ".join(s.messages))
    finally:
        solver.free()
    return rows


class _HeldInputCVode:
    """CVODE (BDF, dense LU, FMU directional derivatives as Jacobian) over one hold
    interval at a time: re-initialized at the interval start, stopped exactly at its end.
    With a compiled ``loop``, the right-hand side and the Jacobian are its C functions."""

    def __init__(self, fmu, owner: Fmu, nx: int, rtol: float, loop: "_CompiledLoop | None" = None):
        from fmpy.sundials import (CV_BDF, CVodeCreate, CVodeInit, CVodeSetLinearSolver,
                                   CVodeSetMaxNumSteps, CVRhsFn, N_VNew_Serial, NV_DATA_S,
                                   SUNContext, SUNContext_Create, SUNDenseMatrix,
                                   SUNLinSol_Dense, SUN_COMM_NULL)
        from fmpy.sundials.libraries import sundials_cvode, sundials_sunmatrixdense

        self.fmu, self.nx = fmu, nx
        self._nvdata = NV_DATA_S
        self.ctx = SUNContext()
        _ok(SUNContext_Create(SUN_COMM_NULL, ctypes.byref(self.ctx)), "SUNContext_Create")
        self.y = N_VNew_Serial(nx, self.ctx)
        self.yarr = np.ctypeslib.as_array(NV_DATA_S(self.y), (nx,))
        self.mem = CVodeCreate(CV_BDF, self.ctx)
        self._rhs = CVRhsFn(self._f) if loop is None else ctypes.cast(loop.lib.pc_rhs, CVRhsFn)
        self._get_states()
        _ok(CVodeInit(self.mem, self._rhs, 0.0, self.y), "CVodeInit")
        tolerances = sundials_cvode.CVodeSStolerances
        tolerances.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double]
        _ok(tolerances(self.mem, rtol, rtol * 1e-2), "CVodeSStolerances")
        self.A = SUNDenseMatrix(nx, nx, self.ctx)
        self.LS = SUNLinSol_Dense(self.y, self.A, self.ctx)
        _ok(CVodeSetLinearSolver(self.mem, self.LS, self.A), "CVodeSetLinearSolver")
        _ok(CVodeSetMaxNumSteps(self.mem, 100000), "CVodeSetMaxNumSteps")
        jac_type = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p,
                                    ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                                    ctypes.c_void_p, ctypes.c_void_p)
        self._jac = jac_type(self._j) if loop is None else ctypes.cast(loop.lib.pc_jac, jac_type)
        if loop is not None:
            set_user_data = sundials_cvode.CVodeSetUserData
            set_user_data.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
            _ok(set_user_data(self.mem, ctypes.addressof(loop.record)), "CVodeSetUserData")
        set_jac = sundials_cvode.CVodeSetJacFn
        set_jac.argtypes = [ctypes.c_void_p, jac_type]
        _ok(set_jac(self.mem, self._jac), "CVodeSetJacFn")
        self._stop = sundials_cvode.CVodeSetStopTime
        self._stop.argtypes = [ctypes.c_void_p, ctypes.c_double]
        self._reinit = sundials_cvode.CVodeReInit
        self._cvode = sundials_cvode.CVode
        self._dense_data = sundials_sunmatrixdense.SUNDenseMatrix_Data
        self._dense_data.argtypes = [ctypes.c_void_p]
        self._dense_data.restype = ctypes.POINTER(ctypes.c_double)
        vr = owner.vr
        self._known = [vr[n] for n in owner.states]
        self._unknown = [vr[n] for n in owner.derivatives]
        self._tret = ctypes.c_double()

    def _get_states(self):
        self.fmu.getContinuousStates(self._nvdata(self.y), self.nx)

    def _f(self, t, y, ydot, _user):
        try:
            self.fmu.setTime(t)
            self.fmu.setContinuousStates(self._nvdata(y), self.nx)
            self.fmu.getContinuousStateDerivatives(self._nvdata(ydot), self.nx)
        except Exception:
            return -1  # CVODE reports an unrecoverable RHS failure; the FMU logged why
        return 0

    def _j(self, t, y, _fy, jac, _user, _t1, _t2, _t3):
        try:
            from fmpy.sundials import N_Vector

            self.fmu.setTime(t)
            self.fmu.setContinuousStates(self._nvdata(ctypes.cast(y, N_Vector)), self.nx)
            data = self._dense_data(jac)
            for col in range(self.nx):
                seed = [0.0] * self.nx
                seed[col] = 1.0
                sens = self.fmu.getDirectionalDerivative(self._unknown, self._known, seed)
                for row in range(self.nx):
                    data[col * self.nx + row] = sens[row]  # column-major
        except Exception:
            return -1
        return 0

    def advance(self, t0: float, t1: float) -> None:
        from fmpy.sundials import CV_NORMAL

        self._get_states()
        _ok(self._reinit(self.mem, t0, self.y), "CVodeReInit")
        _ok(self._stop(self.mem, t1), "CVodeSetStopTime")
        flag = self._cvode(self.mem, t1, self.y, ctypes.byref(self._tret), CV_NORMAL)
        if flag < 0:
            raise PlantError(f"CVODE failed with flag {flag} in [{t0}, {t1}] s")
        self.fmu.setTime(t1)
        self.fmu.setContinuousStates(self._nvdata(self.y), self.nx)

    def free(self) -> None:
        from fmpy.sundials import CVodeFree
        from fmpy.sundials.libraries import sundials_core

        CVodeFree(ctypes.byref(ctypes.c_void_p(self.mem)))
        for name, obj in (("SUNLinSolFree", self.LS), ("SUNMatDestroy", self.A), ("N_VDestroy", self.y)):
            fun = getattr(sundials_core, name)
            fun.argtypes = [ctypes.c_void_p]
            fun(obj)
        free_ctx = sundials_core.SUNContext_Free
        free_ctx.argtypes = [ctypes.c_void_p]
        free_ctx(ctypes.byref(self.ctx))


class _DriveRecord(ctypes.Structure):
    """The ``pc_drive`` record of ``drive_loop.c`` (same fields, same order)."""

    _fields_ = [("fmi3", ctypes.c_int), ("failed_call", ctypes.c_int), ("status", ctypes.c_int),
                *((name, ctypes.c_void_p) for name in ("instance", "set_real", "get_real", "do_step", "set_time",
                                                       "set_states", "get_states", "get_derivatives",
                                                       "get_directional", "u_refs")),
                ("n_u", ctypes.c_size_t), ("y_refs", ctypes.c_void_p), ("n_y", ctypes.c_size_t),
                ("state_refs", ctypes.c_void_p), ("derivative_refs", ctypes.c_void_p), ("n_x", ctypes.c_size_t),
                *((name, ctypes.c_void_p) for name in ("cvode_mem", "y", "cvode_reinit", "cvode_set_stop_time",
                                                       "cvode", "nv_data", "dense_data"))]


#: ``drive_loop.c``'s call codes (``CALL_*``), as the error messages name them.
_CALLS = {1: "setting the inputs", 2: "reading the outputs", 3: "the step (doStep)", 4: "setting the time",
          5: "the continuous states", 6: "CVodeReInit", 7: "CVodeSetStopTime", 8: "CVODE"}


def _loop_library():
    """``drive_loop.c`` compiled and loaded (once per process and cache folder)."""
    from pycontrol.cache import current
    from pycontrol.kernels import shared_library

    key = str(current().root)
    if key not in _LIBRARIES:
        source = (Path(__file__).parent / "drive_loop.c").read_text()
        lib = shared_library(source, stem="drive_loop")
        for name in ("pc_drive_cs", "pc_drive_me"):
            fun = getattr(lib, name)
            fun.argtypes = [ctypes.POINTER(_DriveRecord), *(ctypes.c_void_p,) * 2, ctypes.c_size_t, ctypes.c_void_p]
            fun.restype = ctypes.c_size_t
        _LIBRARIES[key] = lib
    return _LIBRARIES[key]


_LIBRARIES: dict[str, ctypes.CDLL] = {}


class _CompiledLoop:
    """The held-command loop of one simulation in C (``drive_loop.c``): the record of the
    FMU's functions and value references, the held commands and the rows it fills."""

    def __init__(self, s: _Session, u: np.ndarray, t: np.ndarray, interface: str):
        from pycontrol.plant.fmi_versions import CS_ROLES, ME_ROLES, loop_entry_points

        self.session, self.lib = s, _loop_library()
        self.t = np.ascontiguousarray(t, dtype=float)
        self.u = np.ascontiguousarray(u, dtype=float)
        self.rows = np.empty((self.t.size, len(SIGNALS)))
        vr = s.owner.vr
        refs = {name: np.array([vr[n] for n in names], dtype=np.uint32)
                for name, names in (("u", INPUTS), ("y", SIGNALS), ("x", s.owner.states),
                                    ("dx", s.owner.derivatives))}
        self._refs = refs  # kept alive while the record points into them
        fmi3, functions = loop_entry_points(s.fmu, ME_ROLES if interface == "ModelExchange" else CS_ROLES)
        self.record = _DriveRecord(fmi3=int(fmi3), instance=getattr(s.fmu.component, "value", s.fmu.component), **functions,
                                   u_refs=refs["u"].ctypes.data, n_u=len(INPUTS),
                                   y_refs=refs["y"].ctypes.data, n_y=len(SIGNALS),
                                   state_refs=refs["x"].ctypes.data, derivative_refs=refs["dx"].ctypes.data,
                                   n_x=len(s.owner.states))

    def cs(self) -> np.ndarray:
        """Co-Simulation: the rows (N, len(SIGNALS)) at the hold instants."""
        return self._run(self.lib.pc_drive_cs)

    def me(self, solver: "_HeldInputCVode") -> np.ndarray:
        """Model Exchange with ``solver`` (made with this loop): the rows at the hold instants."""
        from fmpy.sundials.libraries import sundials_core, sundials_cvode, sundials_sunmatrixdense

        r = self.record
        r.cvode_mem, r.y = solver.mem, ctypes.cast(solver.y, ctypes.c_void_p).value
        for field, function in (("cvode_reinit", sundials_cvode.CVodeReInit),
                                ("cvode_set_stop_time", sundials_cvode.CVodeSetStopTime),
                                ("cvode", sundials_cvode.CVode), ("nv_data", sundials_core.N_VGetArrayPointer),
                                ("dense_data", sundials_sunmatrixdense.SUNDenseMatrix_Data)):
            setattr(r, field, ctypes.cast(function, ctypes.c_void_p).value)
        return self._run(self.lib.pc_drive_me)

    def _run(self, function) -> np.ndarray:
        done = function(ctypes.byref(self.record), self.t.ctypes.data, self.u.ctypes.data, self.t.size,
                        self.rows.ctypes.data)
        messages = self.session.messages
        if done < self.t.size:
            call, status, t = _CALLS.get(self.record.failed_call, "?"), self.record.status, self.t[done]
            if self.record.failed_call == 8:
                raise PlantError("; ".join(messages) or f"CVODE failed with flag {status} in "
                                 f"[{t}, {self.t[done + 1]}] s")
            raise PlantError("; ".join(messages) or f"the FMU refused {call} (status {status}) in the hold at "
                             f"t = {t} s")
        if messages:
            raise PlantError("; ".join(messages))
        return self.rows


def _ok(flag: int, what: str) -> None:
    if flag != 0:
        raise PlantError(f"{what} failed with flag {flag}")

