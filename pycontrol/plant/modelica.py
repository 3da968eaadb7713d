"""The Modelica plant as an explicit ODE in CasADi.

pymoca flattens ``modelica/ContourArm`` to implicit residuals
``F(der(x), x, z, u, p) = 0``; this module turns them into ``der(x) = f(x, u, p)`` and
``y = h(x, u, p)`` by symbolic elimination: every equation in which an unknown appears
linearly with a constant coefficient is solved for it (sorting and tearing, as a
Modelica tool would); what remains must be linear in the remaining unknowns (the mass
matrix system of the coupled links) and is solved symbolically. Nothing is numeric here.

The result, :class:`ExplicitModel`, is the single source of the plant equations for the
FMU build, the reference simulation and the tests' cross-checks.
"""

from __future__ import annotations

import fnmatch
import hashlib
import math
import os
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import casadi as ca

from pycontrol.errors import ModelError
from pycontrol.resources import modelica_dir

#: The class at the FMU boundary.
TOP_MODEL = "ContourArm.ServoArm"


@dataclass(frozen=True)
class Variable:
    """One scalar at the model boundary (or a state), with its Modelica attributes.

    ``start`` is the default value of a parameter, the start value of a state.
    ``min`` is the declared lower bound (``-inf`` when none); ``positive`` marks the
    parameters whose description says ``(> 0)``: zero is refused for those too.
    """

    name: str
    unit: str
    description: str
    start: float
    min: float = -math.inf
    max: float = math.inf
    positive: bool = False


@dataclass(frozen=True)
class Experiment:
    """The model's ``experiment`` annotation [s]."""

    start_time: float
    stop_time: float
    tolerance: float
    interval: float


@dataclass(frozen=True)
class ExplicitModel:
    """``der(x) = ode(x, u, p)``, ``y = out(x, u, p)``, ``x(0) = init(p)``.

    Shapes: x (nx,), u (nu,), p (np,), y (ny,). The CasADi functions are SX functions
    (expanded), ready for code generation and for CasADi's integrators.
    """

    name: str
    states: tuple[Variable, ...]
    derivatives: tuple[str, ...]
    inputs: tuple[Variable, ...]
    outputs: tuple[Variable, ...]
    parameters: tuple[Variable, ...]
    ode: ca.Function
    out: ca.Function
    init: ca.Function
    experiment: Experiment
    description: str
    #: ``F(xdot, x, z, u, p) = 0``: the flat model's equations before elimination, with the
    #: algebraic variables ``z`` named in :attr:`algebraics` (what the inverse dynamics solve).
    residual: ca.Function | None = None
    algebraics: tuple[str, ...] = ()
    #: The top class's parameter names in declaration order.
    declaration_order: tuple[str, ...] = ()

    @property
    def parameter_defaults(self) -> dict[str, float]:
        """Parameter name -> default value (SI units)."""
        return {v.name: v.start for v in self.parameters}

    def parameter_vector(self, overrides: dict[str, float] | None = None) -> list[float]:
        """Default parameter vector with ``overrides`` applied; unknown names are refused."""
        values = self.parameter_defaults
        for key, value in (overrides or {}).items():
            if key not in values:
                raise ModelError(f"unknown parameter {key!r}; known: {', '.join(values)}")
            values[key] = float(value)
        return [values[v.name] for v in self.parameters]


def _parse_tree(model_dir: Path):
    """Parse every ``.mo`` file below ``model_dir`` into one pymoca AST tree."""
    from pymoca import parser

    tree = None
    for root, _dirs, files in sorted(os.walk(model_dir)):
        for item in sorted(fnmatch.filter(files, "*.mo")):
            path = os.path.join(root, item)
            with open(path, encoding="utf-8") as handle:
                try:
                    parsed = parser.parse(handle.read())
                except Exception as exc:  # pymoca raises bare Exceptions on syntax errors
                    line = re.search(r"line (\d+)", str(exc))
                    raise ModelError(f"{path}{f', line {line.group(1)}' if line else ''}: cannot parse: {exc}") from exc
            if tree is None:
                tree = parsed
            else:
                tree.extend(parsed)
    if tree is None:
        raise ModelError(f"no Modelica files below {model_dir}")
    return tree


def _class(tree, dotted: str):
    node = tree
    for part in dotted.split("."):
        try:
            node = node.classes[part]
        except KeyError:
            raise ModelError(f"class {dotted!r} not found (no {part!r})") from None
    return node


def _experiment(cls) -> Experiment:
    """Read ``annotation(experiment(...))`` of a parsed class."""
    values = {}
    for arg in getattr(cls.annotation, "arguments", []):
        comp = getattr(arg.value, "component", None)
        if comp is None or comp.name != "experiment":
            continue
        for inner in arg.value.modifications[0].arguments:
            values[inner.value.component.name] = float(inner.value.modifications[0].value)
    missing = {"StartTime", "StopTime", "Tolerance", "Interval"} - values.keys()
    if missing:
        raise ModelError(f"experiment annotation lacks {sorted(missing)}")
    return Experiment(values["StartTime"], values["StopTime"], values["Tolerance"], values["Interval"])


def _next_explicit(equations: list, pending: dict[str, ca.SX], *, parametric: bool = False):
    """First (equation index, unknown name, expression) where the unknown appears
    linearly with a constant non-zero coefficient, or None.

    ``parametric`` (the inverse dynamics, a triangular system): instead, the first
    equation left with a single unknown, linear in it with a coefficient free of unknowns
    and not structurally zero (an expression in the knowns and parameters, such as
    ``Kt Kv Kp``). Each unknown is then computed from the knowns the way its equation
    states it (the motor torque from the mechanics, not back from the command).
    """
    if parametric:
        unknowns = ca.vertcat(*pending.values())
        for k, eq in enumerate(equations):
            present = [] if eq is None else [(n, s) for n, s in pending.items() if ca.depends_on(eq, s)]
            if len(present) == 1:
                name, sym = present[0]
                coeff = ca.jacobian(eq, sym)
                if not coeff.is_zero() and not ca.depends_on(coeff, unknowns):
                    return k, name, -ca.substitute(eq, sym, 0) / coeff
        return None
    for k, eq in enumerate(equations):
        if eq is None:
            continue
        for name, sym in pending.items():
            if not ca.depends_on(eq, sym):
                continue
            coeff = ca.jacobian(eq, sym)
            if not coeff.is_constant() or float(ca.evalf(coeff)) == 0.0:
                continue
            rest = ca.substitute(eq, sym, 0)
            if ca.depends_on(rest, sym):  # appears non-linearly as well
                continue
            return k, name, -rest / float(ca.evalf(coeff))
    return None


def _eliminate(equations: list[ca.SX], unknowns: list[ca.SX], *, parametric: bool = False) -> dict[str, ca.SX]:
    """Solve ``equations == 0`` for ``unknowns`` symbolically.

    Returns name -> expression free of every unknown. Raises :class:`ModelError` when the
    system is not solvable this way (non-linear loop, singular structure). ``parametric``
    (the inverse dynamics): coefficients may be expressions in the knowns (see
    :func:`_next_explicit`), and equations left without unknowns must vanish identically
    (``der(q) = qd`` once both are given).
    """
    equations = list(equations)
    pending = {u.name(): u for u in unknowns}
    solved: dict[str, ca.SX] = {}
    while pending:
        step = _next_explicit(equations, pending, parametric=parametric)
        if step is not None:
            k, name, expr = step
            sym = pending.pop(name)
            equations[k] = None
            equations = [None if e is None else ca.substitute(e, sym, expr) for e in equations]
            solved = {n: ca.substitute(e, sym, expr) for n, e in solved.items()}
            solved[name] = expr
            continue
        if parametric:
            unknown_vec = ca.vertcat(*pending.values())
            for k, eq in enumerate(equations):
                if eq is not None and not ca.depends_on(eq, unknown_vec):
                    if not ca.simplify(eq).is_zero():
                        raise ModelError(f"an equation constrains the given motion alone: {eq} = 0")
                    equations[k] = None
        # What is left must be linear in the remaining unknowns: A(x, p) v = b.
        rest_eqs = [e for e in equations if e is not None]
        syms = list(pending.values())
        if len(rest_eqs) != len(syms):
            raise ModelError(
                f"{len(rest_eqs)} equations left for unknowns {sorted(pending)}: not square")
        res = ca.vertcat(*rest_eqs)
        vec = ca.vertcat(*syms)
        jac = ca.jacobian(res, vec)
        if ca.depends_on(jac, vec):
            raise ModelError(f"non-linear algebraic loop in {sorted(pending)}")
        rhs = -ca.substitute(res, vec, ca.SX.zeros(vec.shape))
        sol = ca.solve(jac, rhs)  # SX: a symbolic QR of the (2x2 mass-matrix) system
        for i, sym in enumerate(syms):
            solved[sym.name()] = sol[i]
        for name in list(solved):
            solved[name] = ca.substitute(solved[name], vec, sol)
        pending.clear()
    if parametric:
        for eq in equations:
            if eq is not None and not ca.simplify(eq).is_zero():
                raise ModelError(f"an equation constrains the given motion alone: {eq} = 0")
    return solved


def _substitute_parameters(model) -> tuple[list, ca.MX, ca.MX]:
    """Free parameters (top level, numeric defaults) and the substitution of the bound ones
    and of the constants.

    Returns (free parameter pymoca variables, bound symbols, their expressions in free ones).
    """
    free, bound, values = [], [], []
    for var in model.parameters:
        if isinstance(var.value, ca.MX) and not var.value.is_constant():
            bound.append(var.symbol)
            values.append(var.value)
        else:
            free.append(var)
    for var in model.constants:
        bound.append(var.symbol)
        values.append(ca.MX(var.value))
    if not bound:
        return free, ca.MX(), ca.MX()
    b, v = ca.vertcat(*bound), ca.vertcat(*values)
    for _ in range(len(bound)):  # bindings may chain (arm.M1 -> arm.mass1 -> m1)
        if not ca.depends_on(v, b):
            break
        v = ca.substitute(v, b, v)
    if ca.depends_on(v, b):
        raise ModelError("cyclic parameter bindings")
    return free, b, v


def default_model(model_dir: str | os.PathLike | None) -> str:
    """The top model of ``model_dir``: ``<package>.ServoArm`` for a package folder (one
    holding ``package.mo``), :data:`TOP_MODEL` for a folder of packages or None."""
    if model_dir is not None and (Path(model_dir) / "package.mo").is_file():
        return f"{Path(model_dir).name}.ServoArm"
    return TOP_MODEL


def _flatten_error(exc: Exception, model: str, model_dir: Path) -> ModelError:
    """pymoca's flattening error as a :class:`ModelError` naming the file (and the line)
    where the name it cannot resolve is used."""
    found = re.search(r"Unable to resolve (\S+) in scope (\S+)", str(exc))
    where = ""
    if found:
        name, scope = found.group(1), found.group(2).split(".")
        root = model_dir if (model_dir / "package.mo").is_file() and model_dir.name == scope[0] else model_dir / scope[0]
        file = root.joinpath(*scope[1:]).with_suffix(".mo")
        if file.is_file():
            pattern = re.compile(rf"(?<![\w.]){re.escape(name)}\b")
            lines = file.read_text(encoding="utf-8").splitlines()
            number = next((k for k, line in enumerate(lines, 1) if pattern.search(line.split("//", 1)[0])), None)
            where = f"{file}{'' if number is None else f', line {number}'}: "
        hint = f" ({name} is used but not declared: a parameter or variable the model needs is missing)"
    else:
        hint = ""
    return ModelError(f"{where}pymoca could not flatten {model}: {exc}{hint}")


def load_model(model_dir: str | os.PathLike | None = None, model: str | None = None) -> ExplicitModel:
    """Flatten ``model`` with pymoca and return its explicit form (once per process for
    the same folder, model and ``.mo`` files' content: a file edited since is read again).

    Parameters
    ----------
    model_dir : str or PathLike or None
        A package folder (holding ``package.mo``) or a folder of packages; default the
        shipped one (``pycontrol.resources.modelica_dir``).
    model : str or None
        Dotted name of the model class; None: [default_model][pycontrol.plant.modelica.default_model].

    Raises
    ------
    ModelError
        A file does not parse (file and line), a name does not resolve (the file and line
        where it is used), or the model is not an explicit ODE this way.
    """
    model = default_model(model_dir) if model is None else model
    model_dir = modelica_dir() if model_dir is None else Path(model_dir)
    content = hashlib.sha256()
    for path in sorted(model_dir.rglob("*.mo")):
        content.update(path.relative_to(model_dir).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return _load_model(model_dir, model, content.hexdigest())


@lru_cache(maxsize=8)
def _load_model(model_dir: Path, model: str, _content: str) -> ExplicitModel:
    """[`load_model`][pycontrol.plant.modelica.load_model] of a folder whose ``.mo`` files
    hash to ``_content``."""
    from pymoca.backends.casadi.api import generate_model

    tree = _parse_tree(model_dir)
    cls = _class(tree, model)
    try:
        flat = generate_model(tree, model, {"check_balanced": False})
    except Exception as exc:  # pymoca raises bare Exceptions
        raise _flatten_error(exc, model, model_dir) from exc

    def described(name: str, var, positive_ok: bool = True) -> Variable:
        sym = cls.symbols.get(name)
        desc = (sym.comment if sym is not None else "") or name
        unit = getattr(var, "unit", "") or ""
        value = var.value
        if not isinstance(value, (int, float)) or math.isnan(value):
            value = var.start
        if isinstance(value, ca.MX) and not value.is_constant():  # bound, e.g. w(start=w0)
            if bound_syms.numel():
                value = ca.substitute(value, bound_syms, bound_vals)
            defaults = [ca.MX(float(ca.evalf(v.value)) if isinstance(v.value, ca.MX) else float(v.value))
                        for v in free]
            value = ca.substitute(value, ca.vertcat(*[v.symbol for v in free]), ca.vertcat(*defaults))
        if isinstance(value, ca.MX):
            value = float(ca.evalf(value))
        return Variable(
            name=name, unit=unit, description=desc, start=float(value),
            min=float(var.min), max=float(var.max),
            positive=positive_ok and "(> 0)" in desc)

    free, bound_syms, bound_vals = _substitute_parameters(flat)
    # A closed model (ContourArm.Tests) may use `time`: it becomes its last input.
    uses_time = any(ca.depends_on(eq, flat.time) for eq in flat.equations)
    # Work in SX from here: exact symbolic substitution and linear solves, C-friendly.
    groups = {
        "x": [v.symbol for v in flat.states],
        "u": [v.symbol for v in flat.inputs] + ([flat.time] if uses_time else []),
        "p": [v.symbol for v in free], "xdot": [v.symbol for v in flat.der_states],
        "z": [v.symbol for v in flat.alg_states]}
    mx_all = [s for group in groups.values() for s in group]
    sx = {k: [ca.SX.sym(s.name()) for s in group] for k, group in groups.items()}
    sx_all = [s for group in sx.values() for s in group]

    def to_sx(exprs: list[ca.MX]) -> list[ca.SX]:
        if not exprs:
            return []
        bound = ca.vertcat(*exprs)
        if bound_syms.numel():
            bound = ca.substitute(bound, bound_syms, bound_vals)
        fun = ca.Function("to_sx", mx_all, [bound]).expand()
        return ca.vertsplit(fun(*sx_all))

    x, u, p = (ca.vertcat(*sx[k]) for k in ("x", "u", "p"))
    solved = _eliminate(to_sx(list(flat.equations)), sx["xdot"] + sx["z"])
    xdot = ca.vertcat(*[solved[s.name()] for s in sx["xdot"]])
    out_names = list(flat.outputs)
    y = ca.vertcat(*[solved[n] for n in out_names]) if out_names else ca.SX(0, 1)
    free_syms = ca.vertcat(x, u, p)
    for label, expr in (("der(x)", xdot), ("y", y)):
        extra = [s.name() for s in ca.symvar(expr) if not ca.depends_on(free_syms, s)]
        if extra:
            raise ModelError(f"{label} depends on unresolved symbols {extra}")

    initial = list(flat.initial_equations)
    if not initial:  # no initial equations: the states start from their (fixed) start values
        initial = [v.symbol - v.start for v in flat.states]
    init_solved = _eliminate(to_sx(initial), sx["x"])
    x0 = ca.vertcat(*[init_solved[s.name()] for s in sx["x"]])

    ode = ca.Function("ode", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"])
    out = ca.Function("out", [x, u, p], [y], ["x", "u", "p"], ["y"])
    init = ca.Function("init", [p], [x0], ["p"], ["x0"])

    out_vars = {v.symbol.name(): v for v in flat.alg_states}
    z = ca.vertcat(*sx["z"])
    xdot_sym = ca.vertcat(*sx["xdot"])
    residual = ca.Function("residual", [xdot_sym, x, z, u, p], [ca.vertcat(*to_sx(list(flat.equations)))],
                           ["xdot", "x", "z", "u", "p"], ["F"])
    free_names = {v.symbol.name() for v in free}
    return ExplicitModel(
        name=model,
        states=tuple(described(v.symbol.name(), v, positive_ok=False) for v in flat.states),
        derivatives=tuple(s.name() for s in sx["xdot"]),
        inputs=tuple(described(v.symbol.name(), v, positive_ok=False) for v in flat.inputs)
        + ((Variable("time", "s", "Simulation time (closed test models)", 0.0),) if uses_time else ()),
        outputs=tuple(described(n, out_vars[n], positive_ok=False) for n in out_names),
        parameters=tuple(described(v.symbol.name(), v) for v in free),
        ode=ode, out=out, init=init,
        experiment=_experiment(cls),
        description=(getattr(cls, "comment", "") or model),
        residual=residual,
        algebraics=tuple(s.name() for s in sx["z"]),
        declaration_order=tuple(n for n in cls.symbols if n in free_names),
    )


def parameters_markdown(model=None) -> str:
    """The arm's parameters as a Markdown table (name, unit, default, bounds, description),
    from the Modelica declarations of ``model`` (default: :func:`load_model`): the text of
    docs/arm-parameters.md, which a test keeps equal to it. Regenerate with::

        python -c 'from pycontrol.plant.modelica import parameters_markdown as m; print(m(), end="")' \\
            > docs/arm-parameters.md
    """
    import math

    def bounds(v) -> str:
        low = "> 0" if v.positive else (f">= {v.min:g}" if math.isfinite(v.min) else "")
        high = f"<= {v.max:g}" if math.isfinite(v.max) else ""
        return ", ".join(b for b in (low, high) if b) or "any"

    model = load_model() if model is None else model
    lines = ["# The arm's parameters", "",
             "The plant's parameters as the Modelica source declares them "
             "(`pycontrol/data/modelica/ContourArm`), SI units: the defaults of the plant FMU, of a "
             "scenario's `[plant]` and of `[nominal]` with `base = \"plant\"`. Generated by "
             "`pycontrol.plant.modelica.parameters_markdown()`; `tests/test_arm_parameters.py` keeps this "
             "file equal to it.", "",
             "| name | unit | default | bounds | description |", "|---|---|---|---|---|"]
    for v in model.parameters:
        lines.append(f"| `{v.name}` | {v.unit or '1'} | {v.start:g} | {bounds(v)} | {v.description} |")
    return "\n".join(lines) + "\n"
