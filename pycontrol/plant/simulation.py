"""The plant: build, load and simulate the servo-arm FMU, and its reference simulation.

Input semantics, defined once for every path: the commands ``u[k]`` are held constant
over ``[t[k], t[k+1])`` (sample and hold, as a digital servo receives them); the hold
period is the spacing of ``t``. Results are sampled at ``t``: the state at ``t[k]`` and
the feedthrough outputs (``qdd``, ``tau``) evaluated with the command in force from
``t[k]`` on, ``u[k]`` (right limits).

Three simulators honour that contract exactly (the first two for the FMI 3.0 and the
FMI 2.0 archive alike, see :mod:`pycontrol.plant.fmi_versions`):

* ``simulate(..., interface="ModelExchange")``: the FMU's Model Exchange interface
  driven by CVODE (BDF, the FMU's directional derivatives as Jacobian), restarted at
  every hold boundary with a stop time there, so no step crosses a command change.
  (fmpy's own ME loop does not: it lets CVODE run past the points where inputs change.)
* ``simulate(..., interface="CoSimulation")``: the FMU's own embedded integrator, one
  ``fmi3DoStep`` (``fmi2DoStep``) per hold period.
* :func:`reference_simulate`: the same Modelica model in its CasADi form, CasADi's
  IDAS with piecewise-constant controls, tight tolerance; no FMU involved.
"""

from __future__ import annotations

import ctypes
import math
import shutil
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from pycontrol.errors import PlantError

INPUTS = ("u1", "u2")


@dataclass
class PlantResult:
    """Sampled response of the arm.

    Attributes
    ----------
    t : (N,) [s]
    u : (N, 2) [rad], the command held over ``[t[k], t[k+1])``
    q, qd, qdd : (N, 2) [rad], [rad/s], [rad/s^2]
    tau : (N, 2) [N.m], motor torque after saturation
    x, y : (N,) [m], end-effector position (eq. 7)
    source : which simulator produced it
    """

    t: np.ndarray
    u: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    x: np.ndarray
    y: np.ndarray
    source: str = ""
    params: dict[str, float] = field(default_factory=dict)

    @property
    def xy(self) -> np.ndarray:
        """(N, 2) end-effector points [m]."""
        return np.column_stack([self.x, self.y])

    def select(self, index) -> "PlantResult":
        """The samples at ``index`` (an index array or slice) as a new result."""
        return PlantResult(t=self.t[index], u=self.u[index], q=self.q[index], qd=self.qd[index],
                           qdd=self.qdd[index], tau=self.tau[index], x=self.x[index], y=self.y[index],
                           source=self.source, params=self.params)

    def to_csv(self, path: str | Path) -> Path:
        """Write all signals, one row per sample, SI units in the header."""
        path = Path(path)
        cols = {"t[s]": self.t, "u1[rad]": self.u[:, 0], "u2[rad]": self.u[:, 1],
                "q1[rad]": self.q[:, 0], "q2[rad]": self.q[:, 1],
                "qd1[rad/s]": self.qd[:, 0], "qd2[rad/s]": self.qd[:, 1],
                "qdd1[rad/s2]": self.qdd[:, 0], "qdd2[rad/s2]": self.qdd[:, 1],
                "tau1[N.m]": self.tau[:, 0], "tau2[N.m]": self.tau[:, 1],
                "x[m]": self.x, "y[m]": self.y}
        np.savetxt(path, np.column_stack(list(cols.values())), delimiter=",",
                   header=",".join(cols), comments="", fmt="%.17g")
        return path

    def plot(self, ax=None):
        """Joint angles and torques over time (on the two axes ``ax``, or a new figure made
        without pyplot); returns the matplotlib figure."""
        from matplotlib.figure import Figure

        if ax is None:
            fig = Figure(figsize=(7, 5))
            axes = fig.subplots(2, 1, sharex=True)
        else:
            fig, axes = ax[0].figure, ax
        for j in range(2):
            axes[0].plot(self.t, self.q[:, j], label=f"q{j + 1}")
            axes[1].plot(self.t, self.tau[:, j], label=f"tau{j + 1}")
        axes[0].set_ylabel("angle [rad]")
        axes[1].set_ylabel("torque [N.m]")
        axes[1].set_xlabel("t [s]")
        for a in axes:
            a.legend()
        return fig


def default_fmu(cache=None, *, fmi_version: int = 3, log=None) -> Path:
    """The plant FMU built from the shipped Modelica source, from the cache.

    The entry is keyed by :func:`pycontrol.plant.fmu.build.source_digest` (the Modelica
    files, the wrapper, the build code, the tool versions), so an edited source gives a new
    FMU and an unchanged one is built once per cache folder.

    Parameters
    ----------
    cache : a :class:`pycontrol.cache.Cache`; default the environment's
        (:func:`pycontrol.cache.default_root`).
    fmi_version : 3 (default) or 2: the archive's FMI version.
    log : callable taking one line (e.g. ``print``): says when the FMU is built.
    """
    import tempfile

    from pycontrol.cache import Cache, digest
    from pycontrol.plant.fmu.build import MODEL_IDENTIFIER, build_fmu, source_digest

    cache = cache if cache is not None else Cache()
    key = digest({"sources": source_digest(), "fmi_version": fmi_version})
    with cache.lock("fmus", key):  # processes needing it at once build it once
        found = cache.get("fmus", key, suffix=".fmu", log=log)
        if found is not None:
            return found
        if log:
            log(f"building the FMI {fmi_version}.0 plant FMU from the Modelica source into {cache.root / 'fmus'}")
        with tempfile.TemporaryDirectory() as tmp:
            built = build_fmu(Path(tmp) / f"{MODEL_IDENTIFIER}.fmu", fmi_version=fmi_version)
            return cache.put("fmus", key, built.read_bytes(), suffix=".fmu",
                             record={"model": "ContourArm.ServoArm", "fmi_version": fmi_version,
                                     "built_by": "pycontrol.plant.default_fmu"})


def _check_grid(u, t) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    u = np.asarray(u, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise PlantError(f"t must be a 1-D array of at least 2 times, got shape {t.shape}")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise PlantError("t must be finite and strictly increasing")
    if u.shape != (t.size, 2):
        raise PlantError(f"u must have shape ({t.size}, 2) to match t, got {u.shape}")
    return u, t


def write_held_input_csv(path: str | Path, u, *, t) -> Path:
    """Write commands as an input CSV (``time,u1,u2``) that CSV-driven FMI importers
    interpolating linearly between rows (fmi-sim does) read as the same sample and hold.

    Every hold boundary ``t[k]`` gets two rows, ``(t[k], u[k-1])`` then ``(t[k], u[k])``:
    between rows of equal value linear interpolation is constant, and a repeated time is
    an input event where the value switches. The last command ``u[-1]`` acts at ``t[-1]``
    only, so it is not written (the file ends on ``(t[-1], u[-2])``).

    Parameters
    ----------
    path : file to write.
    u : (N, 2) [rad], ``u[k]`` held over ``[t[k], t[k+1])``.
    t : (N,) [s], strictly increasing.
    """
    u, t = _check_grid(u, t)
    times = np.repeat(t, 2)[1:-1]
    values = np.repeat(u[:-1], 2, axis=0)
    path = Path(path)
    np.savetxt(path, np.column_stack([times, values]), delimiter=",", header="time," + ",".join(INPUTS),
               comments="", fmt="%.17g")
    return path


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
        self.vr = {v.name: v.valueReference for v in self.description.modelVariables}
        self.parameters = {v.name: float(v.start) for v in self.description.modelVariables
                           if v.causality == "parameter"}
        variables = self.description.modelVariables
        self.states = [v.name for v in variables
                       if v.derivative is None and any(d.derivative is v for d in variables)]
        self.derivatives = [d.name for d in self.description.modelVariables if d.derivative is not None]
        self.outputs = [v.name for v in self.description.modelVariables if v.causality == "output"]
        self._digest = None

    @property
    def digest(self) -> str:
        """SHA-256 (hex) of the FMU archive's bytes."""
        if self._digest is None:
            from pycontrol.cache import file_digest

            self._digest = file_digest(self.path)
        return self._digest


    def close(self) -> None:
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
        :func:`pycontrol.plant.fmi_versions.open_fmu`), freed on exit.

        Every refused call raises :class:`PlantError` with the FMU's logged message.
        """
        from fmpy.fmi1 import FMICallException

        from pycontrol.plant.fmi_versions import open_fmu

        params = self.check_params(params)
        messages: list[str] = []

        def log(status, message):
            if status >= 2:  # discard, error, fatal
                messages.append(message)

        if interface not in ("ModelExchange", "CoSimulation"):
            raise PlantError(f"interface must be 'ModelExchange' or 'CoSimulation', not {interface!r}")
        try:
            fmu = open_fmu(self.description, self._dir, interface, log)
        except Exception as exc:
            raise PlantError("; ".join(messages) or f"cannot instantiate the FMU: {exc}") from exc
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
            except FMICallException as exc:
                raise PlantError("; ".join(messages) or str(exc)) from None
        finally:
            try:
                fmu.terminate()
            except Exception:  # an instance in error state may refuse; freeing still works
                pass
            fmu.freeInstance()


@dataclass
class _Session:
    fmu: object
    owner: Fmu
    messages: list

    def get(self, names) -> np.ndarray:
        return np.array(self.fmu.getFloat64([self.owner.vr[n] for n in names]))

    def set(self, names, values) -> None:
        self.fmu.setFloat64([self.owner.vr[n] for n in names], [float(v) for v in values])


_SIGNALS = ("q1", "q2", "qd1", "qd2", "qdd1", "qdd2", "tau1", "tau2", "x", "y")


def _result(t, u, rows: np.ndarray, source: str, params) -> PlantResult:
    rows = np.asarray(rows)
    return PlantResult(t=t, u=u, q=rows[:, 0:2], qd=rows[:, 2:4], qdd=rows[:, 4:6],
                       tau=rows[:, 6:8], x=rows[:, 8], y=rows[:, 9], source=source,
                       params=dict(params or {}))


def simulate(u, *, t, params: dict[str, float] | None = None,
             interface: str = "ModelExchange", tolerance: float | None = None,
             fmu: Fmu | str | Path | None = None) -> PlantResult:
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
    """
    u, t = _check_grid(u, t)
    owner = fmu if isinstance(fmu, Fmu) else Fmu(fmu)
    try:
        with owner.instance(interface, params, tolerance=tolerance, start_time=t[0], u0=u[0]) as s:
            if interface == "CoSimulation":
                rows = _run_cs(s, u, t)
            else:
                rows = _run_me(s, u, t, tolerance if tolerance is not None
                               else float(owner.description.defaultExperiment.tolerance))
    finally:
        if owner is not fmu:
            owner.close()
    return _result(t, u, rows, f"fmu:{interface}", params)


def _run_cs(s: _Session, u: np.ndarray, t: np.ndarray) -> np.ndarray:
    """One fmi3DoStep (fmi2DoStep) per hold. The FMI calls take preallocated ctypes arrays:
    the per-step cost is then the FMU's integration plus three ctypes calls, not list
    conversions."""
    from pycontrol.plant.fmi_versions import raw_cs_calls

    vr = s.owner.vr
    u_refs, u_buf, y_refs, y_buf, set_inputs, get_outputs, do_step = raw_cs_calls(s.fmu, 2, len(_SIGNALS))
    u_refs[:] = [vr[n] for n in INPUTS]
    y_refs[:] = [vr[n] for n in _SIGNALS]
    rows = np.empty((t.size, len(_SIGNALS)))
    for k in range(t.size):
        u_buf[0], u_buf[1] = u[k]
        set_inputs()
        get_outputs()
        rows[k] = np.ctypeslib.as_array(y_buf)
        if k + 1 < t.size:
            do_step(t[k], t[k + 1] - t[k])
    return rows


def _run_me(s: _Session, u: np.ndarray, t: np.ndarray, rtol: float) -> np.ndarray:
    fmu = s.fmu
    fmu.updateDiscreteStates()
    fmu.enterContinuousTimeMode()
    nx = len(s.owner.states)
    solver = _HeldInputCVode(fmu, s.owner, nx, rtol)
    rows = np.empty((t.size, len(_SIGNALS)))
    try:
        for k in range(t.size):
            s.set(INPUTS, u[k])
            fmu.setTime(t[k])
            rows[k] = s.get(_SIGNALS)
            if k + 1 < t.size:
                solver.advance(t[k], t[k + 1])
                if s.messages:
                    raise PlantError("; ".join(s.messages))
    finally:
        solver.free()
    return rows


class _HeldInputCVode:
    """CVODE (BDF, dense LU, FMU directional derivatives as Jacobian) over one hold
    interval at a time: re-initialized at the interval start, stopped exactly at its end."""

    def __init__(self, fmu, owner: Fmu, nx: int, rtol: float):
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
        self._rhs = CVRhsFn(self._f)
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
        self._jac = jac_type(self._j)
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


def _ok(flag: int, what: str) -> None:
    if flag != 0:
        raise PlantError(f"{what} failed with flag {flag}")


@lru_cache(maxsize=8)
def _reference_integrator(n: int, dt_key: tuple, rtol: float, atol: float):
    import casadi as ca

    from pycontrol.plant.modelica import load_model

    model = load_model()
    x = ca.SX.sym("x", len(model.states))
    u = ca.SX.sym("u", len(model.inputs))
    p = ca.SX.sym("p", len(model.parameters))
    grid = np.array(dt_key)
    dae = {"x": x, "u": u, "p": p, "ode": model.ode(x, u, p)}
    return ca.integrator("reference", "idas", dae, float(grid[0]), list(grid[1:]),
                         {"abstol": atol, "reltol": rtol, "max_num_steps": 100000})


def reference_simulate(u, *, t, params: dict[str, float] | None = None,
                       rtol: float = 1e-12, atol: float = 1e-14) -> PlantResult:
    """Simulate the Modelica model in its CasADi form (no FMU): CasADi IDAS with the
    commands as piecewise-constant controls on the grid ``t``. Same contract as
    :func:`simulate`. IDAS's initial-condition solve fails for ``v_fric`` <= 1e-6 rad/s
    with big friction (a :class:`PlantError` says so); both FMU solvers cope there."""
    from pycontrol.plant.modelica import ModelError, load_model

    u, t = _check_grid(u, t)
    model = load_model()
    try:
        p = np.array(model.parameter_vector(params))
    except ModelError as exc:
        raise PlantError(str(exc)) from None
    x0 = np.asarray(model.init(p)).ravel()
    integ = _reference_integrator(t.size, tuple(t), rtol, atol)
    try:
        sol = integ(x0=x0, u=u[:-1].T, p=p)
    except RuntimeError as exc:  # IDAS gave up (seen for v_fric <= 1e-6 rad/s at rest)
        detail = str(exc).strip().splitlines()[-1]
        raise PlantError(f"reference integrator (CasADi IDAS, rtol {rtol:g}) failed: {detail}; "
                         "very small v_fric makes the problem stiff, simulate() copes") from None
    xs = np.column_stack([x0, np.asarray(sol["xf"])])  # (nx, N)
    rows = np.asarray(model.out(xs, u.T, p)).T  # CasADi evaluates column by column
    return _result(t, u, rows, "casadi:idas", params)

