"""CasADi functions compiled to C once per machine and loaded from the cache.

CasADi's virtual machine evaluates an SX function column by column; for the batch
evaluations this project makes (a network over every quadrature node of a 10 s
trajectory, the fit's normal equations over thousands of patterns) that costs seconds.
:func:`compiled` generates the C code of the functions (CasADi code generation), compiles
it with the system C compiler and loads it (``casadi.external``). CasADi 3.7.2's own shell
JIT was not used: the same fit gave different results from run to run through it.

Reproducible: optimized IEEE arithmetic (no ``-ffast-math``, no contraction into fused
multiply-adds, the ABI's baseline instruction set, :data:`CFLAGS`), so one library gives
the same bits for the same inputs in every process. The library is a cache entry
(:class:`pycontrol.cache.Cache`, kind ``kernels``) keyed by the generated source (a row
kernel's by what its source is generated from: its function's serialization, the form
of the map, CasADi's version), the compiler's version line and the flags: verified on
load, rebuilt when altered or when it does not load (another machine's library).
[`shared_library`][pycontrol.kernels.shared_library] compiles and loads hand-written C
the same way (the plant driver's held-command loops, [`fmu_driver`][pycontrol.plant.fmu_driver]).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from pycontrol.errors import ContourError

#: Compiler flags of every kernel (see the module docstring).
CFLAGS = ("-O2", "-fPIC", "-shared", "-std=c99", "-ffp-contract=off")


class KernelError(ContourError):
    """A kernel cannot be compiled or loaded."""


@lru_cache(maxsize=None)
def _compiler() -> tuple[str, str]:
    """(path, first line of ``--version``) of the C compiler: ``$CC``, else ``cc``."""
    name = os.environ.get("CC", "cc")
    path = shutil.which(name)
    if path is None:
        raise KernelError(f"no C compiler {name!r} on PATH: pycontrol compiles its CasADi kernels "
                          "(install gcc or set CC)")
    version = subprocess.run([path, "--version"], capture_output=True, text=True).stdout
    return path, (version.splitlines() or ["unknown"])[0]


def _source(functions, stem: str) -> str:
    """The C source of ``functions`` (CasADi code generation)."""
    generator = ca.CodeGenerator(f"{stem}.c", {"with_header": False})
    for function in functions:
        generator.add(function)
    return generator.dump()


def compiled(functions, *, stem: str, cache=None, made_from: dict | None = None,
             names: list[str] | None = None) -> dict[str, ca.Function]:
    """CasADi functions as one compiled shared library, built once per cache folder.

    Parameters
    ----------
    functions : CasADi functions with distinct names (they become the C symbols), or,
        with ``made_from``, a callable returning them, called only when the library must
        be compiled.
    stem : a name for messages.
    cache : a :class:`pycontrol.cache.Cache`; default :func:`pycontrol.cache.current`
        (the one the CLI's ``--cache`` or the API's ``cache=`` chose, else the
        environment's).
    made_from : JSON of everything the functions and so their C source are made from
        (CasADi's version among it): the library is keyed by it instead of by the
        generated source, so a cached one loads without building the functions or
        generating their code (for a network's row kernel that saves ~0.4 s per process).
    names : the functions' names, with ``made_from``.

    Returns
    -------
    name -> the loaded function (``casadi.external``).
    """
    from pycontrol.cache import current, digest

    cache = cache if cache is not None else current()
    _, version = _compiler()
    if made_from is None:
        names, source = [f.name() for f in functions], _source(functions, stem)
        identity = {"source": hashlib.sha256(source.encode()).hexdigest()}
    elif not names:
        raise KernelError(f"kernel {stem}: made_from needs the functions' names")
    else:
        source, identity = None, {"made_from": made_from}
    key = digest({**identity, "compiler": version, "flags": CFLAGS})

    def generate():
        if source is not None:
            return source
        built_functions = functions()
        if sorted(f.name() for f in built_functions) != sorted(names):
            raise KernelError(f"kernel {stem}: built {[f.name() for f in built_functions]}, named {names}")
        return _source(built_functions, stem)

    return _cached_library(cache, key, stem, generate, {"stem": stem, "functions": names, "compiler": version},
                           lambda library: {name: ca.external(name, str(library)) for name in names})


def shared_library(source: str, *, stem: str, cache=None) -> ctypes.CDLL:
    """A C source compiled once per cache folder (with :data:`CFLAGS`, keyed by the source,
    the compiler's version line and the flags, like the kernels) and loaded with ctypes.

    Parameters
    ----------
    source : str
        The C source.
    stem : str
        A name for messages and the cache record.
    cache : pycontrol.cache.Cache or None
        Default [`current`][pycontrol.cache.current].

    Returns
    -------
    ctypes.CDLL
        The loaded library.
    """
    from pycontrol.cache import current, digest

    cache = cache if cache is not None else current()
    _, version = _compiler()
    key = digest({"source": hashlib.sha256(source.encode()).hexdigest(), "compiler": version, "flags": CFLAGS})
    return _cached_library(cache, key, stem, lambda: source, {"stem": stem, "compiler": version},
                           lambda library: ctypes.CDLL(str(library)))


def _cached_library(cache, key: str, stem: str, generate, record: dict, load):
    """``load(path)`` of the library cached under ``key``, compiled from ``generate()`` (its
    C source) when it is missing or does not load (another machine's library)."""
    with cache.lock("kernels", key):  # processes needing the same library compile it once
        library = cache.get("kernels", key, suffix=".so")
        if library is not None:
            try:
                return load(library)
            except (RuntimeError, OSError):
                pass  # intact bytes that do not load: rebuild
        cc, _ = _compiler()
        with tempfile.TemporaryDirectory(prefix="pycontrol-kernel-") as tmp:
            c_file, built = Path(tmp) / f"{stem}.c", Path(tmp) / f"{stem}.so"
            c_file.write_text(generate())
            # relative names: the library's bytes do not depend on the temporary folder
            run = subprocess.run([cc, *CFLAGS, c_file.name, "-o", built.name, "-lm"], cwd=tmp, capture_output=True,
                                 text=True)
            if run.returncode != 0:
                raise KernelError(f"compiling kernel {stem} with {cc} failed:\n{run.stderr[-2000:]}")
            library = cache.put("kernels", key, built.read_bytes(), suffix=".so", record=record)
    try:
        return load(library)
    except (RuntimeError, OSError) as exc:
        raise KernelError(f"kernel {library} was rebuilt but does not load: {exc}") from None


#: Samples per call of a row-evaluation kernel (:func:`evaluate_rows`).
BLOCK = 4096
#: How :func:`row_kernel` builds a kernel from its function: part of the kernel's cache
#: key in place of the generated source (change it when the construction changes).
ROW_KERNEL_FORM = "densified outputs, serial map over BLOCK columns, last input shared"
_row_kernels: dict[str, ca.Function] = {}


def row_kernel(f: ca.Function, *, cache=None) -> ca.Function:
    """``f`` with dense outputs, mapped over :data:`BLOCK` columns (all inputs but the last,
    the parameters, one column per sample), compiled (:func:`compiled`); loaded once per
    process."""
    function_sha = hashlib.sha256(f.serialize().encode()).hexdigest()
    tag = function_sha[:16]
    kernel = _row_kernels.get(tag)
    if kernel is None:
        name = f"{f.name()}_rows_{tag}"

        def build():
            # dense outputs: the buffers below are dense arrays (a structural zero of an output,
            # such as a regressor a joint does not depend on, would shift the others)
            args = f.mx_in()
            dense = ca.Function(f"{f.name()}_dense", args, [ca.densify(out) for out in f.call(args)])
            return [dense.map(name, "serial", BLOCK, [f.n_in() - 1], [])]

        made_from = {"row_kernel": ROW_KERNEL_FORM, "function_sha256": function_sha, "name": name, "block": BLOCK,
                     "casadi": ca.__version__}
        kernel = _row_kernels[tag] = compiled(build, stem=name, cache=cache, made_from=made_from, names=[name])[name]
    return kernel


def evaluate_rows(f: ca.Function, rows, theta, *, cache=None) -> list:
    """``f(x_1[k], ..., x_m[k], theta)`` for every row k, compiled.

    Parameters
    ----------
    f : CasADi function of column-vector inputs, the last one the parameters.
    rows : m arrays (N, n_i), row k holding sample k of input i.
    theta : the parameters (P,).

    Returns
    -------
    one array (N, size of output o) per output of ``f``.

    The kernel reads and writes NumPy memory through CasADi's buffer interface: a block of
    rows of a C-ordered (N, n) array is the column-major (n, B) matrix the kernel takes, so
    nothing is copied or converted but the last, padded block.
    """
    kernel = row_kernel(f, cache=cache)
    rows = [np.ascontiguousarray(x, dtype=float) for x in rows]
    count = rows[0].shape[0]
    theta = np.ascontiguousarray(theta, dtype=float).ravel()
    outputs = [np.empty((-(-count // BLOCK) * BLOCK, f.size1_out(i) * f.size2_out(i))) for i in range(f.n_out())]
    inputs = [np.zeros((BLOCK, x.shape[1])) for x in rows]  # the padded last block
    buf, trigger = kernel.buffer()
    buf.set_arg(len(rows), memoryview(theta))
    for start in range(0, count, BLOCK):
        stop = start + BLOCK
        if stop <= count:
            blocks = [x[start:stop] for x in rows]
        else:
            for pad, x in zip(inputs, rows):
                pad[:count - start] = x[start:]
            blocks = inputs
        for i, block in enumerate(blocks):
            buf.set_arg(i, memoryview(block))
        for i, out in enumerate(outputs):
            buf.set_res(i, memoryview(out[start:stop]))
        trigger()
    return [out[:count] for out in outputs]
