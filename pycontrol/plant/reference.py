"""The plant's reference simulation: the Modelica model in its CasADi form, no FMU
involved (the contract of :mod:`pycontrol.plant.result`)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from pycontrol.errors import PlantError
from pycontrol.plant.result import PlantResult, check_grid, from_rows


def _model(modelica):
    """The explicit model of ``modelica`` (a package, or None: the shipped one)."""
    from pycontrol.plant.modelica import load_model

    return load_model() if modelica is None else modelica.explicit_model()


@lru_cache(maxsize=8)
def _reference_integrator(n: int, dt_key: tuple, rtol: float, atol: float, modelica=None):
    import casadi as ca

    model = _model(modelica)
    x = ca.SX.sym("x", len(model.states))
    u = ca.SX.sym("u", len(model.inputs))
    p = ca.SX.sym("p", len(model.parameters))
    grid = np.array(dt_key)
    dae = {"x": x, "u": u, "p": p, "ode": model.ode(x, u, p)}
    return ca.integrator("reference", "idas", dae, float(grid[0]), list(grid[1:]),
                         {"abstol": atol, "reltol": rtol, "max_num_steps": 100000})


def reference_simulate(u, *, t, params: dict[str, float] | None = None,
                       rtol: float = 1e-12, atol: float = 1e-14, modelica=None) -> PlantResult:
    """Simulate the Modelica model in its CasADi form (no FMU): CasADi IDAS with the
    commands as piecewise-constant controls on the grid ``t``. Same contract as
    [simulate][pycontrol.plant.fmu_driver.simulate]; ``modelica`` is the
    [ModelicaPackage][pycontrol.plant.package.ModelicaPackage] simulated (None: the
    shipped one). IDAS's initial-condition solve fails for ``v_fric`` <= 1e-6 rad/s with
    big friction (a [PlantError][pycontrol.errors.PlantError] says so); both FMU solvers
    cope there."""
    from pycontrol.plant.modelica import ModelError

    u, t = check_grid(u, t)
    model = _model(modelica)
    try:
        p = np.array(model.parameter_vector(params))
    except ModelError as exc:
        raise PlantError(str(exc)) from None
    x0 = np.asarray(model.init(p)).ravel()
    integ = _reference_integrator(t.size, tuple(t), rtol, atol, modelica)
    try:
        sol = integ(x0=x0, u=u[:-1].T, p=p)
    except RuntimeError as exc:  # IDAS gave up (seen for v_fric <= 1e-6 rad/s at rest)
        detail = str(exc).strip().splitlines()[-1]
        raise PlantError(f"reference integrator (CasADi IDAS, rtol {rtol:g}) failed: {detail}; "
                         "very small v_fric makes the problem stiff, simulate() copes") from None
    xs = np.column_stack([x0, np.asarray(sol["xf"])])  # (nx, N)
    rows = np.asarray(model.out(xs, u.T, p)).T  # CasADi evaluates column by column
    return from_rows(t, u, rows, "casadi:idas", params)

