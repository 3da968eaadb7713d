"""Build the plant FMU from the Modelica source, with nothing hand-edited in between.

Route: Modelica --pymoca--> implicit CasADi residuals --:mod:`pycontrol.plant.modelica`-->
explicit ODE --CasADi code generation--> C functions, compiled with the project's
model-independent core (``model_core.c``: state machine, checks, the embedded
Dormand-Prince/Rosenbrock integrator of Co-Simulation) and one FMI front end into one FMU:
``fmi3_wrapper.c`` (FMI 3.0: Model Exchange with directional and adjoint derivatives, and
Co-Simulation) or ``fmi2_wrapper.c`` (FMI 2.0: the same, directional derivatives only).
The two versions are separate archives built from the same source and generated code,
as the Modelica Association's Reference FMUs are.

Each archive carries a binary per platform (:data:`PLATFORMS`: x86_64-linux with ``cc``,
x86_64-windows with MinGW-w64, aarch64-linux with the aarch64 cross gcc; by default all
the machine can build) and its C sources with their build description, so an importer
elsewhere can compile them (docs/platforms.md). The compiles run in parallel through a
cache of object files (:func:`compile_binaries`): the cross builds cost once per cache.

Why not ``casadi.DaeBuilder.export_fmu``: it writes Model Exchange only (no
Co-Simulation for importers that need it), its exported initial states ignore
``set_init`` (the states start from their ``start`` values, not from ``q1_0 ...``), and
it has no place for the parameter checks and non-finite input checks the plant needs.
The wrapper here is small, model-independent and tested against fmpy's validator and a
second importer (fmi-sim).
"""

from __future__ import annotations

import functools
import hashlib
import io
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import casadi as ca

from pycontrol.cache import atomic_write
from pycontrol.errors import ModelError
from pycontrol.plant.fmu.description import (Description, Unknown, Variable, build_description, model_description,
                                             number)
from pycontrol.plant.modelica import ExplicitModel
from pycontrol.plant.package import ModelicaPackage

MODEL_IDENTIFIER = "ServoArm"
#: The FMI front end of each version, and the model core they share.
FRONT_ENDS = {2: Path(__file__).with_name("fmi2_wrapper.c"), 3: Path(__file__).with_name("fmi3_wrapper.c")}
CORE = [Path(__file__).with_name("model_core.c"), Path(__file__).with_name("model_core.h")]
#: What every FMU of the project shares with the front ends: ``fmu_common.c`` (logging,
#: state-machine checks, FMU states), the core interface (``fmu_core.h``) and the FMI
#: functions the two front ends share (``fmu_front_end.h``); the headers follow the C file.
COMMON = [Path(__file__).with_name("fmu_common.c"), Path(__file__).with_name("fmu_core.h"),
          Path(__file__).with_name("fmu_front_end.h")]
#: Initial-state parameters: fixed (take effect at initialization only); the rest are tunable.
FIXED_PARAMETERS = ("q1_0", "q2_0", "qd1_0", "qd2_0")
DEFAULT_OUT = Path("fmus") / f"{MODEL_IDENTIFIER}.fmu"
#: The default FMI 2.0 archive, beside the FMI 3.0 one.
DEFAULT_OUT_FMI2 = Path("fmus") / f"{MODEL_IDENTIFIER}-fmi2.fmu"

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


def plant_description(model: ExplicitModel, token: str, tool: str) -> Description:
    """What the plant FMU is (:class:`pycontrol.plant.fmu.description.Description`): its
    variables in value-reference order, its model structure, ME and CS with directional and
    adjoint derivatives; :func:`pycontrol.plant.fmu.description.model_description` writes
    it in FMI 3.0's or 2.0's schema."""
    vr = value_references(model)
    exp = model.experiment
    variables = [Variable("time", vr["time"], "independent", "continuous", "Simulation time", unit="s")]
    for v in model.parameters:
        variables.append(Variable(v.name, vr[v.name], "parameter", "fixed" if v.name in FIXED_PARAMETERS else "tunable",
                                  v.description, unit=v.unit, start=v.start,
                                  min=v.min if v.min > float("-inf") else None))
    # The commands are held, yet declared continuous: declared discrete, fmpy's own ME loop
    # held them exactly (3e-10 rad instead of ~1e-5), but fmpy 0.3.32 then scans all input
    # events at every step (O(N^2): 7.5 s instead of 0.5 s for 10 s at 1 ms through
    # fmpy.simulate_fmu, CS). Co-Simulation importers set them at communication points and
    # pycontrol.plant restarts at every hold, so both hold them exactly as they are.
    for v in model.inputs:
        variables.append(Variable(v.name, vr[v.name], "input", "continuous", v.description, unit=v.unit,
                                  start=v.start))
    for causality, group in (("output", model.outputs), ("local", model.states)):
        for v in group:
            variables.append(Variable(v.name, vr[v.name], causality, "continuous", v.description, unit=v.unit,
                                      initial="calculated"))
    for v, d in zip(model.states, model.derivatives):
        variables.append(Variable(d, vr[d], "local", "continuous", "Time derivative of " + v.name,
                                  unit={"rad": "rad/s", "rad/s": "rad/s2"}.get(v.unit), initial="calculated",
                                  derivative_of=v.name))
    pattern = _jacobian_pattern(model)
    knowns = [v.name for v in model.states] + [v.name for v in model.inputs]

    def unknown(name: str, row: int) -> Unknown:
        return Unknown(name, tuple(k for k, on in zip(knowns, pattern[row]) if on))

    nx = len(model.states)
    return Description(
        model_identifier=MODEL_IDENTIFIER, model_name=model.name, description=model.description, token=token,
        tool=tool, variables=tuple(sorted(variables, key=lambda v: v.value_reference)),
        outputs=tuple(unknown(v.name, nx + i) for i, v in enumerate(model.outputs)),
        derivatives=tuple(unknown(d, i) for i, d in enumerate(model.derivatives)),
        initial_unknowns=tuple(Unknown(n) for n in [v.name for v in model.outputs] + [v.name for v in model.states]
                               + list(model.derivatives)),
        experiment={"startTime": number(exp.start_time), "stopTime": number(exp.stop_time),
                    "tolerance": number(exp.tolerance), "stepSize": number(exp.interval)},
        model_exchange=True, directional_derivatives=True, adjoint_derivatives=True,
        error_category="Refused calls and failures: the message names the variable or parameter")


@dataclass(frozen=True)
class Platform:
    """A platform an FMU carries a binary for.

    Attributes
    ----------
    name : the FMI 3.0 platform tuple, the ``binaries/`` folder of an FMI 3.0 archive.
    fmi2 : the folder of an FMI 2.0 archive. FMI 2.0 names six (``win32 win64 linux32
        linux64 darwin32 darwin64``) and none for 64-bit ARM; ``aarch64-linux`` there is
        FMI 3.0's tuple, read only by FMI 2.0 importers that look for FMI 3.0-style names
        (fmpy 0.3.32 does not: on an aarch64 Linux host it loads ``binaries/linux64`` of an
        FMI 2.0 archive; there, use the FMI 3.0 archive, or compile the shipped sources).
    suffix : the shared library's file suffix.
    compiler : the compiler that builds it on another host (the cross compiler).
    flags : its flags beyond the common ones.
    """

    name: str
    fmi2: str
    suffix: str
    compiler: str
    flags: tuple[str, ...] = ()
    #: the Debian package of the cross compiler (the error message's advice)
    package: str = ""

    def folder(self, fmi_version: int) -> str:
        """The ``binaries/`` folder of this platform in an archive of ``fmi_version``."""
        return self.fmi2 if fmi_version == 2 else self.name


#: The platforms the FMUs can carry, by FMI 3.0 tuple. The Windows DLL is linked with
#: ``-static-libgcc`` so that it imports only Windows system DLLs (KERNEL32.dll and the C
#: runtime msvcrt.dll; no libgcc_s or libwinpthread beside it).
PLATFORMS = {
    "x86_64-linux": Platform("x86_64-linux", "linux64", ".so", "x86_64-linux-gnu-gcc", ("-fPIC",),
                             "gcc-x86-64-linux-gnu"),
    "x86_64-windows": Platform("x86_64-windows", "win64", ".dll", "x86_64-w64-mingw32-gcc", ("-static-libgcc",),
                               "gcc-mingw-w64-x86-64"),
    "aarch64-linux": Platform("aarch64-linux", "aarch64-linux", ".so", "aarch64-linux-gnu-gcc", ("-fPIC",),
                              "gcc-aarch64-linux-gnu libc6-dev-arm64-cross"),
}


def host_platform() -> Platform:
    """This machine's platform (its compiler is ``cc``)."""
    import platform

    machine = {"AMD64": "x86_64", "arm64": "aarch64"}.get(platform.machine(), platform.machine())
    system = {"Darwin": "darwin", "Windows": "windows"}.get(platform.system(), platform.system().lower())
    name = f"{machine}-{system}"
    if name in PLATFORMS:
        return PLATFORMS[name]
    fmi2 = {"darwin": "darwin", "windows": "win"}.get(system, system) + ("64" if sys.maxsize > 2 ** 32 else "32")
    suffix = {"darwin": ".dylib", "windows": ".dll"}.get(system, ".so")
    return Platform(name, fmi2, suffix, "cc", () if system == "windows" else ("-fPIC",))


def _platform(fmi_version: int = 3) -> str:
    """The binaries/ folder name of this machine: FMI 3.0's ``x86_64-linux`` style, FMI 2.0's ``linux64``."""
    return host_platform().folder(fmi_version)


def _compiler(platform: Platform, cc: str) -> str:
    return cc if platform.name == host_platform().name else platform.compiler


def available_platforms(cc: str = "cc") -> tuple[str, ...]:
    """The platforms this machine can build: its own, and each whose cross compiler is on
    the PATH; in :data:`PLATFORMS` order, the host first when it is not there."""
    host = host_platform().name
    found = [name for name, p in PLATFORMS.items() if name == host or shutil.which(p.compiler)]
    return tuple(found if host in found else [host] + found)


def resolve_platforms(platforms=None, cc: str = "cc") -> tuple[str, ...]:
    """The platform tuples to build: ``platforms`` (names, or one comma-separated string),
    checked, in :data:`PLATFORMS` order; None: :func:`available_platforms`.

    Raises :class:`ModelError` for an unknown name or a platform whose cross compiler is
    missing (the message names the compiler and its Debian package)."""
    if platforms is None:
        return available_platforms(cc)
    if isinstance(platforms, str):
        platforms = [p for p in platforms.split(",") if p.strip()]
    names = [p.strip() for p in platforms]
    host = host_platform()
    known = {**PLATFORMS, host.name: host}
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise ModelError(f"unknown platform {', '.join(unknown) or '(none given)'}: known are "
                         f"{', '.join(known)}")
    for name in names:
        compiler = _compiler(known[name], cc)
        if shutil.which(compiler) is None:
            advice = (f" (Debian: apt-get install {known[name].package}; or bash scripts/install-tools.sh)"
                      if known[name].package else "")
            raise ModelError(f"building for {name} needs the cross compiler {compiler}, which is not on the "
                             f"PATH{advice}")
    order = list(known)
    return tuple(sorted(set(names), key=order.index))


def code_files() -> list[Path]:
    """The project's code a plant FMU is built from: the C front ends, core and common code,
    this build code, the description builder and the Modelica translation."""
    here = Path(__file__).parent
    return list(FRONT_ENDS.values()) + CORE + COMMON + [here / "build.py", here / "description.py",
                                                      here.parent / "modelica.py", here.parent / "package.py"]


def source_digest(modelica=None, platforms=None) -> str:
    """SHA-256 (hex) of everything a plant FMU is built from: the Modelica package's
    content (:attr:`pycontrol.plant.package.ModelicaPackage.digest`: its top model, its
    files' names and bytes), the C wrapper, this build code and the Modelica translation,
    the versions of pymoca and CasADi, and the platforms it carries binaries for
    (``platforms`` as :func:`resolve_platforms` takes them; None: all this machine can
    build). Two builds with the same digest give the same FMU bytes (the archive has fixed
    member dates, the DLL no link time stamp), so it keys the FMU's cache entry.

    Parameters
    ----------
    modelica : ModelicaPackage or str or Path or None
        The package (or its folder); None: the shipped one.
    platforms : str or list of str or None
        See [resolve_platforms][pycontrol.plant.fmu.build.resolve_platforms].
    """
    import pymoca

    package = modelica if isinstance(modelica, ModelicaPackage) else ModelicaPackage.at(modelica)
    h = hashlib.sha256(f"{package.digest}|pymoca {pymoca.__version__}|casadi {ca.__version__}|".encode())
    h.update(("platforms " + ",".join(resolve_platforms(platforms)) + "|").encode())
    for path in code_files():
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def build_fmu(out: str | Path = DEFAULT_OUT, *, fmi_version: int = 3, modelica=None, model: str | None = None,
              cc: str = "cc", platforms=None, objects=True) -> Path:
    """Build ``out`` (an FMI 3.0 or 2.0 FMU with ME and CS) from a Modelica package.

    Parameters
    ----------
    out : str or Path
        The FMU file to write.
    fmi_version : int
        3 (default) or 2.
    modelica : ModelicaPackage or str or Path or None
        The package, or its folder (holding ``package.mo``); None: the shipped one.
    model : str or None
        The top model inside the package (None: ``ServoArm``).
    cc : str
        The host's C compiler.
    platforms : str or list of str or None
        The binaries it carries ([resolve_platforms][pycontrol.plant.fmu.build.resolve_platforms];
        default all this machine can build).
    objects : Cache or bool or None
        The compiled-object cache ([package_fmu][pycontrol.plant.fmu.build.package_fmu]).

    Returns
    -------
    Path
        The FMU; its modelDescription records the package's name, top model and digest.

    Raises
    ------
    ModelError
        The package breaks the FMU contract ([check_contract][pycontrol.plant.package.check_contract])
        or does not translate (file and line), a compile fails (the compiler's output), a
        platform's cross compiler is missing, or ``fmi_version`` is neither 2 nor 3.
    """
    import pymoca

    if fmi_version not in FRONT_ENDS:
        raise ModelError(f"fmi_version must be 2 or 3, not {fmi_version!r}")
    package = modelica if isinstance(modelica, ModelicaPackage) else ModelicaPackage.at(modelica, model)
    platforms = resolve_platforms(platforms, cc)
    front_end = FRONT_ENDS[fmi_version]
    out = Path(out)
    model = package.explicit_model()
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
        for name in sources + [CORE[1].name] + [p.name for p in COMMON[1:]]:
            digest.update((src / name).read_bytes())
        digest.update(repr([(v.name, v.start, v.min, v.positive) for v in model.parameters]).encode())
        token = instantiation_token(digest.hexdigest())
        (src / "model_info.h").write_text(_model_info(model, funcs, token))
        if fmi_version == 3:
            (src / "buildDescription.xml").write_text(build_description(sources, MODEL_IDENTIFIER))
        description = replace(plant_description(model, token, tool),
                              source={"package": package.name, "model": package.class_name, "sha256": package.digest})
        (tmp / "modelDescription.xml").write_text(model_description(description, fmi_version, sources))
        data = package_fmu(tmp, sources, fmi_version=fmi_version, cc=cc, platforms=platforms, objects=objects)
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


#: The flags of every compile, on every platform (a platform's own follow: -fPIC).
COMPILE_FLAGS = ("-O2", "-std=c99", "-fvisibility=hidden", "-Wall", "-Werror", "-Wno-unused-function",
                 "-Wno-unused-variable", "-Wno-unused-but-set-variable")


@functools.lru_cache(maxsize=None)
def _compiler_identity(compiler: str) -> str:
    """What names the compiler in an object's cache key: its path, target and version."""
    out = [shutil.which(compiler) or compiler]
    for flag in ("-dumpmachine", "-dumpfullversion"):
        proc = subprocess.run([compiler, flag], capture_output=True, text=True)
        out.append(proc.stdout.strip())
    return "|".join(out)


def _object_cache(objects):
    if objects is True:
        from pycontrol.cache import Cache

        return Cache()
    return objects or None


def _run(cmd: list[str], what: str) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise ModelError(f"{what} failed ({' '.join(cmd)}):\n{proc.stdout}{proc.stderr}")


def _compile(platform: Platform, compiler: str, src: Path, source: str, obj: Path, cache) -> None:
    """``src/source`` into the object file ``obj``, through the object cache: the key is the
    compiler (path, target, version), the flags and the preprocessed source, so an object
    is compiled once per cache folder."""
    cmd = [compiler, "-c", *COMPILE_FLAGS, *platform.flags, f"-I{fmi_headers_dir()}", f"-I{src}"]
    if cache is None:
        _run(cmd + ["-o", str(obj), str(src / source)], f"compiling {source} for {platform.name}")
        return
    # the key: the source as preprocessed (-P: no line markers, which name the temporary
    # folder), so a source is keyed by what it uses of its headers: the controller's table
    # is the same object in the FMI 3.0 and 2.0 archives, whose instantiation tokens differ
    proc = subprocess.run([compiler, "-E", "-P", *cmd[2:], str(src / source)], capture_output=True)
    if proc.returncode != 0:
        _run(cmd + ["-o", str(obj), str(src / source)], f"compiling {source} for {platform.name}")
    h = hashlib.sha256("\0".join([_compiler_identity(compiler), *cmd[1:-2], source]).encode())
    h.update(proc.stdout)
    key = h.hexdigest()
    with cache.lock("fmu-objects", key):
        found = cache.get("fmu-objects", key, suffix=".o")
        if found is None:
            _run(cmd + ["-o", str(obj), str(src / source)], f"compiling {source} for {platform.name}")
            found = cache.put("fmu-objects", key, obj.read_bytes(), suffix=".o",
                              record={"source": source, "platform": platform.name, "compiler": compiler})
        else:
            shutil.copyfile(found, obj)


def compile_binaries(root: Path, sources: list[str], *, fmi_version: int, model_identifier: str = MODEL_IDENTIFIER,
                     cc: str = "cc", platforms=None, objects=True) -> dict[str, Path]:
    """Compile ``root/sources/<sources>`` into ``root/binaries/<folder>/<model_identifier><suffix>``
    for each platform (:func:`resolve_platforms`), the compiles in parallel (one per CPU);
    returns platform tuple -> library. ``objects``: the object cache (True: the default
    :class:`pycontrol.cache.Cache`; a Cache; None or False: compile everything)."""
    src = root / "sources"
    host = host_platform()
    known = {**PLATFORMS, host.name: host}
    chosen = [known[name] for name in resolve_platforms(platforms, cc)]
    cache = _object_cache(objects)
    libraries: dict[str, Path] = {}
    with tempfile.TemporaryDirectory() as build, ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        build = Path(build)
        compiles = {}
        for platform in chosen:
            (build / platform.name).mkdir()
            for source in sources:
                obj = build / platform.name / (Path(source).stem + ".o")
                compiles[platform.name, source] = pool.submit(_compile, platform, _compiler(platform, cc), src,
                                                              source, obj, cache)
        for job in compiles.values():
            job.result()

        def link(platform: Platform) -> None:
            folder = root / "binaries" / platform.folder(fmi_version)
            folder.mkdir(parents=True, exist_ok=True)
            library = folder / f"{model_identifier}{platform.suffix}"
            # a DLL without a link time stamp, at a fixed preferred base (ld's automatic one
            # hashes the output path, a temporary folder): the same sources, the same bytes
            extra = (["-Wl,--no-insert-timestamp", "-Wl,--disable-auto-image-base"]
                     if platform.suffix == ".dll" and platform is not host else [])
            objs = [str(build / platform.name / (Path(s).stem + ".o")) for s in sources]
            _run([_compiler(platform, cc), "-shared", *platform.flags, *extra, "-o", str(library), *objs, "-lm"],
                 f"linking {library.name} for {platform.name}")
            libraries[platform.name] = library

        for job in [pool.submit(link, platform) for platform in chosen]:
            job.result()
    return libraries


def package_fmu(root: Path, sources: list[str], *, fmi_version: int, model_identifier: str = MODEL_IDENTIFIER,
                cc: str = "cc", platforms=None, objects=True) -> bytes:
    """Compile ``root/sources/<sources>`` into ``root/binaries/<platform>/`` for each
    platform (:func:`compile_binaries`) and zip ``root`` (modelDescription.xml, sources/,
    binaries/) with fixed member dates; returns the bytes.

    Raises :class:`ModelError` with the compiler's output when compiling fails.
    """
    compile_binaries(root, sources, fmi_version=fmi_version, model_identifier=model_identifier, cc=cc,
                     platforms=platforms, objects=objects)
    archive = io.BytesIO()
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as z:
        for path in sorted(p for p in root.rglob("*") if p.is_file()):
            info = zipfile.ZipInfo(str(path.relative_to(root)), date_time=(2001, 9, 10, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, path.read_bytes())
    return archive.getvalue()
