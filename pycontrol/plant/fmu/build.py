"""Build the plant FMU from the Modelica source, with nothing hand-edited in between.

Route: Modelica --pymoca--> implicit CasADi residuals --:mod:`pycontrol.plant.modelica`-->
explicit ODE --CasADi code generation--> C functions, compiled with the project's
model-independent core (``model_core.c``: state machine, checks, the embedded
Dormand-Prince/Rosenbrock integrator of Co-Simulation) and one FMI front end into one FMU:
``fmi3_wrapper.c`` (FMI 3.0: Model Exchange with directional and adjoint derivatives, and
Co-Simulation) or ``fmi2_wrapper.c`` (FMI 2.0: the same, directional derivatives only).
The two versions are separate archives built from the same source and generated code,
as the Modelica Association's Reference FMUs are.

Why not ``casadi.DaeBuilder.export_fmu``: it writes Model Exchange only (no
Co-Simulation for importers that need it), its exported initial states ignore
``set_init`` (the states start from their ``start`` values, not from ``q1_0 ...``), and
it has no place for the parameter checks and non-finite input checks the plant needs.
The wrapper here is small, model-independent and tested against fmpy's validator and a
second importer (fmi-sim).
"""

from __future__ import annotations

import hashlib
import io
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import casadi as ca

from pycontrol.cache import atomic_write
from pycontrol.errors import ModelError
from pycontrol.plant.modelica import TOP_MODEL, ExplicitModel, load_model
from pycontrol.resources import modelica_dir

MODEL_IDENTIFIER = "ServoArm"
#: The FMI front end of each version, and the model core they share.
FRONT_ENDS = {2: Path(__file__).with_name("fmi2_wrapper.c"), 3: Path(__file__).with_name("fmi3_wrapper.c")}
CORE = [Path(__file__).with_name("model_core.c"), Path(__file__).with_name("model_core.h")]
#: What every FMU of the project shares with the front ends: the core interface
#: (``fmu_core.h``) and ``fmu_common.c`` (logging, state-machine checks, FMU states).
COMMON = [Path(__file__).with_name("fmu_common.c"), Path(__file__).with_name("fmu_core.h")]
#: Initial-state parameters: fixed (take effect at initialization only); the rest are tunable.
FIXED_PARAMETERS = ("q1_0", "q2_0", "qd1_0", "qd2_0")
DEFAULT_OUT = Path("fmus") / f"{MODEL_IDENTIFIER}.fmu"
#: The default FMI 2.0 archive, beside the FMI 3.0 one.
DEFAULT_OUT_FMI2 = Path("fmus") / f"{MODEL_IDENTIFIER}-fmi2.fmu"

#: Every unit the model uses: the FMI type declared for it and its SI base-unit exponents.
#: Variables refer to these types (declaredType) rather than carrying a unit attribute,
#: as Modelica tools do; some importers (fmi-sim) accept units only that way.
UNIT_TYPES = {
    "s": ("Time", {"s": 1}),
    "1/s": ("LoopGain", {"s": -1}),
    "rad": ("Angle", {"rad": 1}),
    "rad/s": ("AngularVelocity", {"rad": 1, "s": -1}),
    "rad/s2": ("AngularAcceleration", {"rad": 1, "s": -2}),
    "m": ("Length", {"m": 1}),
    "kg": ("Mass", {"kg": 1}),
    "kg.m2": ("MomentOfInertia", {"kg": 1, "m": 2}),
    "N.m": ("Torque", {"kg": 1, "m": 2, "s": -2}),
    "N.m.s/rad": ("RotationalDampingConstant", {"kg": 1, "m": 2, "s": -1, "rad": -1}),
    "N.m.s2/rad": ("TorqueConstant", {"kg": 1, "m": 2, "rad": -1}),
}


def fmi_headers_dir() -> Path:
    """The FMI 2.0 and 3.0 headers that ship with fmpy (its ``c-code`` folder)."""
    import fmpy

    path = Path(fmpy.__file__).parent / "c-code"
    for header in ("fmi2Functions.h", "fmi3Functions.h"):
        if not (path / header).exists():
            raise ModelError(f"FMI header {header} not found in {path}")
    return path


def _generated_functions(model: ExplicitModel) -> list[ca.Function]:
    x, u, p = (ca.SX.sym(n, model.ode.size1_in(i)) for i, n in enumerate("xup"))
    xdot = model.ode(x, u, p)
    y = model.out(x, u, p)
    jac = ca.densify(ca.jacobian(ca.vertcat(xdot, y), ca.vertcat(x, u)))
    p0 = ca.SX.sym("p", model.init.size1_in(0))
    return [
        ca.Function("model_ode", [x, u, p], [xdot]),
        ca.Function("model_out", [x, u, p], [y]),
        ca.Function("model_init", [p0], [model.init(p0)]),
        ca.Function("model_jac", [x, u, p], [jac]),
    ]


def _jacobian_pattern(model: ExplicitModel) -> list[list[int]]:
    """Structural dependency of [der(x); y] (rows) on [x; u] (columns), 0/1."""
    x, u, p = (ca.SX.sym(n, model.ode.size1_in(i)) for i, n in enumerate("xup"))
    sp = ca.jacobian(ca.vertcat(model.ode(x, u, p), model.out(x, u, p)), ca.vertcat(x, u)).sparsity()
    dense = [[0] * sp.size2() for _ in range(sp.size1())]
    for r, c in zip(*sp.get_triplet()):
        dense[r][c] = 1
    return dense


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_double(v: float) -> str:
    if v == float("inf"):
        return "INFINITY"
    if v == float("-inf"):
        return "-INFINITY"
    return repr(float(v))


def _model_info(model: ExplicitModel, funcs: list[ca.Function], token: str) -> str:
    nx, nu, ny, np_ = len(model.states), len(model.inputs), len(model.outputs), len(model.parameters)
    pattern = _jacobian_pattern(model)
    params = model.parameters
    lines = [
        "/* Generated by pycontrol.plant.fmu.build from the Modelica source. Do not edit. */",
        "#ifndef MODEL_INFO_H", "#define MODEL_INFO_H", "#include <math.h>",
        f"#define INSTANTIATION_TOKEN {_c_string(token)}",
        f"#define NX {nx}", f"#define NU {nu}", f"#define NY {ny}", f"#define NP {np_}",
        f"#define DEFAULT_TOLERANCE {model.experiment.tolerance!r}",
        f"#define SZ_ARG {max(f.sz_arg() for f in funcs)}",
        f"#define SZ_RES {max(f.sz_res() for f in funcs)}",
        f"#define SZ_IW {max(f.sz_iw() for f in funcs)}",
        f"#define SZ_W {max(f.sz_w() for f in funcs)}",
        "#define VR_TIME 0", "#define VR_P0 1", "#define VR_U0 (VR_P0 + NP)",
        "#define VR_Y0 (VR_U0 + NU)", "#define VR_X0 (VR_Y0 + NY)", "#define VR_DX0 (VR_X0 + NX)",
        "#define VR_END (VR_DX0 + NX)",
        "static const char* const PARAM_NAMES[NP] = {" + ", ".join(_c_string(v.name) for v in params) + "};",
        "static const char* const PARAM_DESCRIPTIONS[NP] = {"
        + ", ".join(_c_string(v.description) for v in params) + "};",
        "static const double PARAM_DEFAULT[NP] = {" + ", ".join(_c_double(v.start) for v in params) + "};",
        "static const double PARAM_MIN[NP] = {" + ", ".join(_c_double(v.min) for v in params) + "};",
        "static const int PARAM_POSITIVE[NP] = {" + ", ".join(str(int(v.positive)) for v in params) + "};",
        "static const int PARAM_FIXED[NP] = {"
        + ", ".join(str(int(v.name in FIXED_PARAMETERS)) for v in params) + "};",
        "static const char* const INPUT_NAMES[NU] = {" + ", ".join(_c_string(v.name) for v in model.inputs) + "};",
        "static const char* const OUTPUT_NAMES[NY] = {" + ", ".join(_c_string(v.name) for v in model.outputs) + "};",
        "static const char* const STATE_NAMES[NX] = {" + ", ".join(_c_string(v.name) for v in model.states) + "};",
        "static const unsigned char JAC_PATTERN[NX + NY][NX + NU] = {"
        + ", ".join("{" + ", ".join(map(str, row)) + "}" for row in pattern) + "};",
        "#endif", "",
    ]
    return "\n".join(lines)


def value_references(model: ExplicitModel) -> dict[str, int]:
    """Variable name -> FMI value reference (the layout ``model_info.h`` encodes)."""
    names = (["time"] + [v.name for v in model.parameters] + [v.name for v in model.inputs]
             + [v.name for v in model.outputs] + [v.name for v in model.states] + list(model.derivatives))
    return {n: i for i, n in enumerate(names)}


def _attr(**kw) -> str:
    return " ".join(f"{k}={quoteattr(str(v))}" for k, v in kw.items() if v is not None)


def _type(unit: str | None) -> str | None:
    return UNIT_TYPES[unit][0] if unit else None


def _fmt(v: float) -> str:
    return repr(float(v))


def model_description(model: ExplicitModel, token: str, tool: str) -> str:
    """modelDescription.xml (FMI 3.0) of the FMU."""
    vr = value_references(model)
    units = sorted({v.unit for v in (*model.parameters, *model.inputs, *model.outputs, *model.states) if v.unit}
                   | {"s"})
    unknown = [u for u in units if u not in UNIT_TYPES]
    if unknown:
        raise ModelError(f"units without a base-unit definition in pycontrol.plant.fmu.build: {unknown}")
    caps = ('canGetAndSetFMUState="true" canSerializeFMUState="true" '
            'providesDirectionalDerivatives="true" providesAdjointDerivatives="true"')
    exp = model.experiment
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<fmiModelDescription fmiVersion="3.0" {_attr(modelName=model.name, description=model.description, instantiationToken=token, generationTool=tool, variableNamingConvention="structured")}>',
           f'  <ModelExchange modelIdentifier="{MODEL_IDENTIFIER}" {caps} needsCompletedIntegratorStep="false"/>',
           f'  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" {caps} '
           'canHandleVariableCommunicationStepSize="true" canReturnEarlyAfterIntermediateUpdate="false" '
           'hasEventMode="false" maxOutputDerivativeOrder="0"/>',
           "  <UnitDefinitions>"]
    for unit in units:
        base = " ".join(f'{k}="{e}"' for k, e in UNIT_TYPES[unit][1].items())
        out.append(f'    <Unit name={quoteattr(unit)}><BaseUnit {base}/></Unit>')
    out.append("  </UnitDefinitions>")
    out.append("  <TypeDefinitions>")
    for unit in units:
        out.append(f'    <Float64Type name="{UNIT_TYPES[unit][0]}" quantity="{UNIT_TYPES[unit][0]}" unit={quoteattr(unit)}/>')
    out += ["  </TypeDefinitions>",
            "  <LogCategories>",
            '    <Category name="logStatusError" description="Refused calls and failures: the message names the variable or parameter"/>',
            '    <Category name="logStatusWarning" description="Warnings"/>',
            "  </LogCategories>",
            f'  <DefaultExperiment startTime="{_fmt(exp.start_time)}" stopTime="{_fmt(exp.stop_time)}" '
            f'tolerance="{_fmt(exp.tolerance)}" stepSize="{_fmt(exp.interval)}"/>',
            "  <ModelVariables>",
            f'    <Float64 {_attr(name="time", valueReference=0, causality="independent", variability="continuous", description="Simulation time", declaredType="Time")}/>']
    for v in model.parameters:
        variability = "fixed" if v.name in FIXED_PARAMETERS else "tunable"
        mn = _fmt(v.min) if v.min > float("-inf") else None
        out.append(f'    <Float64 {_attr(name=v.name, valueReference=vr[v.name], causality="parameter", variability=variability, description=v.description, declaredType=_type(v.unit), min=mn, start=_fmt(v.start))}/>')
    # The commands are held, yet declared continuous: declared discrete, fmpy's own ME loop
    # held them exactly (3e-10 rad instead of ~1e-5), but fmpy 0.3.32 then scans all input
    # events at every step (O(N^2): 7.5 s instead of 0.5 s for 10 s at 1 ms through
    # fmpy.simulate_fmu, CS). Co-Simulation importers set them at communication points and
    # pycontrol.plant restarts at every hold, so both hold them exactly as they are.
    for v in model.inputs:
        out.append(f'    <Float64 {_attr(name=v.name, valueReference=vr[v.name], causality="input", variability="continuous", description=v.description, declaredType=_type(v.unit), start=_fmt(v.start))}/>')
    for v in model.outputs:
        out.append(f'    <Float64 {_attr(name=v.name, valueReference=vr[v.name], causality="output", variability="continuous", initial="calculated", description=v.description, declaredType=_type(v.unit))}/>')
    for v in model.states:
        out.append(f'    <Float64 {_attr(name=v.name, valueReference=vr[v.name], causality="local", variability="continuous", initial="calculated", description=v.description, declaredType=_type(v.unit))}/>')
    for v, d in zip(model.states, model.derivatives):
        dunit = {"rad": "rad/s", "rad/s": "rad/s2"}.get(v.unit)
        out.append(f'    <Float64 {_attr(name=d, valueReference=vr[d], causality="local", variability="continuous", initial="calculated", derivative=vr[v.name], description="Time derivative of " + v.name, declaredType=_type(dunit))}/>')
    out.append("  </ModelVariables>")
    pattern = _jacobian_pattern(model)
    knowns = [vr[v.name] for v in model.states] + [vr[v.name] for v in model.inputs]

    def deps(row: int) -> str:
        refs = [str(k) for k, on in zip(knowns, pattern[row]) if on]
        return f'dependencies="{" ".join(refs)}" dependenciesKind="{" ".join(["dependent"] * len(refs))}"'

    nx = len(model.states)
    out.append("  <ModelStructure>")
    for i, v in enumerate(model.outputs):
        out.append(f'    <Output valueReference="{vr[v.name]}" {deps(nx + i)}/>')
    for i, d in enumerate(model.derivatives):
        out.append(f'    <ContinuousStateDerivative valueReference="{vr[d]}" {deps(i)}/>')
    for name in [v.name for v in model.outputs] + [v.name for v in model.states] + list(model.derivatives):
        out.append(f'    <InitialUnknown valueReference="{vr[name]}"/>')
    out += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(out)


def build_description(sources: list[str], model_identifier: str = MODEL_IDENTIFIER) -> str:
    """sources/buildDescription.xml (FMI 3.0) naming the C ``sources`` to compile."""
    files = "\n".join(f'      <SourceFile name="{s}"/>' for s in sources)
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiBuildDescription fmiVersion="3.0">\n'
            f'  <BuildConfiguration modelIdentifier="{model_identifier}">\n'
            '    <SourceFileSet language="C99">\n'
            f"{files}\n    </SourceFileSet>\n  </BuildConfiguration>\n</fmiBuildDescription>\n")


def _platform(fmi_version: int = 3) -> str:
    """The binaries/ folder name: FMI 3.0's ``x86_64-linux`` style, FMI 2.0's ``linux64``."""
    import platform

    if fmi_version == 2:
        system = {"Darwin": "darwin", "Windows": "win"}.get(platform.system(), platform.system().lower())
        return f"{system}{64 if sys.maxsize > 2 ** 32 else 32}"
    machine = {"AMD64": "x86_64", "arm64": "aarch64"}.get(platform.machine(), platform.machine())
    system = {"Darwin": "darwin", "Windows": "windows"}.get(platform.system(), platform.system().lower())
    return f"{machine}-{system}"


def source_digest(model_dir: str | Path | None = None, model_name: str = TOP_MODEL) -> str:
    """SHA-256 (hex) of everything an FMU of ``model_name`` is built from: the Modelica
    files (names and bytes), the C wrapper, this build code and the Modelica translation,
    and the versions of pymoca and CasADi. Two builds with the same digest give the same
    FMU bytes (the archive has fixed member dates), so it keys the default FMU's cache entry."""
    import pymoca

    root = modelica_dir() if model_dir is None else Path(model_dir)
    here = Path(__file__).parent
    h = hashlib.sha256(f"{model_name}|pymoca {pymoca.__version__}|casadi {ca.__version__}|".encode())
    files = sorted(p for p in root.rglob("*") if p.is_file() and (p.suffix == ".mo" or p.name == "package.order"))
    code = list(FRONT_ENDS.values()) + CORE + COMMON + [here / "build.py", here / "fmi2_description.py",
                                              here.parent / "modelica.py"]
    for path in files + code:
        h.update(str(path.relative_to(root) if path.is_relative_to(root) else path.name).encode() + b"\0")
        h.update(path.read_bytes() + b"\0")
    return h.hexdigest()


def build_fmu(out: str | Path = DEFAULT_OUT, *, fmi_version: int = 3, model_dir: str | Path | None = None,
              model_name: str = TOP_MODEL, cc: str = "cc") -> Path:
    """Build ``out`` (an FMI 3.0 or 2.0 FMU with ME and CS) from the Modelica package.

    Returns the FMU path. Raises :class:`ModelError` when a step fails, with the
    compiler's own output, or when ``fmi_version`` is neither 2 nor 3.
    """
    import pymoca

    if fmi_version not in FRONT_ENDS:
        raise ModelError(f"fmi_version must be 2 or 3, not {fmi_version!r}")
    front_end = FRONT_ENDS[fmi_version]
    out = Path(out)
    model = load_model(None if model_dir is None else str(model_dir), model_name)
    funcs = _generated_functions(model)
    tool = f"pycontrol build-fmu (pymoca {pymoca.__version__}, CasADi {ca.__version__})"
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        src = tmp / "sources"
        src.mkdir()
        generate_c(funcs, "model_functions.c", src)
        for path in [front_end, *CORE, *COMMON]:
            shutil.copy(path, src / path.name)
        sources = [front_end.name, CORE[0].name, COMMON[0].name, "model_functions.c"]
        digest = hashlib.sha256()
        for name in sources + [CORE[1].name, COMMON[1].name]:
            digest.update((src / name).read_bytes())
        digest.update(repr([(v.name, v.start, v.min, v.positive) for v in model.parameters]).encode())
        token = instantiation_token(digest.hexdigest())
        (src / "model_info.h").write_text(_model_info(model, funcs, token))
        if fmi_version == 3:
            (src / "buildDescription.xml").write_text(build_description(sources))
            description = model_description(model, token, tool)
        else:
            from pycontrol.plant.fmu.fmi2_description import model_description_fmi2

            description = model_description_fmi2(model, token, tool, sources)
        (tmp / "modelDescription.xml").write_text(description)
        data = package_fmu(tmp, sources, fmi_version=fmi_version, cc=cc)
    return atomic_write(out, data)


def generate_c(functions: list[ca.Function], name: str, folder: Path) -> None:
    """CasADi's C code of ``functions`` into ``folder/name`` (doubles, ``long long int``
    indices, no header: the cores declare what they call)."""
    cg = ca.CodeGenerator(name, {"with_header": False, "casadi_real": "double", "casadi_int": "long long int"})
    for f in functions:
        cg.add(f)
    cg.generate(str(folder) + "/")


def instantiation_token(hex_digest: str) -> str:
    """An FMI instantiation token (GUID form, braces) from a hex digest of the sources."""
    h = hex_digest
    return f"{{{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}}}"


def package_fmu(root: Path, sources: list[str], *, fmi_version: int, model_identifier: str = MODEL_IDENTIFIER,
                cc: str = "cc") -> bytes:
    """Compile ``root/sources/<sources>`` into ``root/binaries/<platform>/`` and zip ``root``
    (modelDescription.xml, sources/, binaries/) with fixed member dates; returns the bytes.

    Raises :class:`ModelError` with the compiler's output when compiling fails.
    """
    src = root / "sources"
    bindir = root / "binaries" / _platform(fmi_version)
    bindir.mkdir(parents=True)
    suffix = ".dll" if sys.platform == "win32" else ".dylib" if sys.platform == "darwin" else ".so"
    so = bindir / f"{model_identifier}{suffix}"
    cmd = [cc, "-shared", "-fPIC", "-O2", "-std=c99", "-fvisibility=hidden", "-Wall", "-Werror",
           "-Wno-unused-function", "-Wno-unused-variable", "-Wno-unused-but-set-variable",
           f"-I{fmi_headers_dir()}", f"-I{src}", "-o", str(so)] + [str(src / s) for s in sources] + ["-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise ModelError(f"compiling the FMU failed ({' '.join(cmd)}):\n{proc.stdout}{proc.stderr}")
    archive = io.BytesIO()
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as z:
        for path in sorted(p for p in root.rglob("*") if p.is_file()):
            info = zipfile.ZipInfo(str(path.relative_to(root)), date_time=(2001, 9, 10, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, path.read_bytes())
    return archive.getvalue()
