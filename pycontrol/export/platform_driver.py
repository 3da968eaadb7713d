"""Run an FMU's binary for one platform where it runs, through the small C importer
``platform_driver.c``: natively for this machine's platform, under wine64 for x86_64-windows,
under qemu-aarch64 for aarch64-linux. For tests/test_platforms.py and
bench/controller_fmu.py.

The driver is compiled per platform and FMI version with that platform's compiler (the
cross compilers of :data:`pycontrol.plant.fmu.build.PLATFORMS`), statically where the
emulator needs nothing else (Windows). Commands go in and outputs come out as the IEEE
754 bits of each double, so no C runtime's decimal conversion stands between the
platforms: what differs between runs is the FMU's arithmetic alone.
"""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
import tempfile
import zipfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pycontrol.errors import ModelError
from pycontrol.plant.fmu.build import PLATFORMS, _compiler, fmi_headers_dir, host_platform

SOURCE = Path(__file__).with_name("platform_driver.c")
#: Wine's 64-bit loader (Debian's wine64 package); ``wine64`` on the PATH otherwise.
WINE64 = "/usr/lib/wine/wine64"
#: qemu-user's aarch64 emulator and the root of the aarch64 C library (libc6-arm64-cross).
QEMU_AARCH64 = "qemu-aarch64"
AARCH64_ROOT = "/usr/aarch64-linux-gnu"


class ToolMissing(ModelError):
    """A compiler or an emulator a platform's run needs is not installed."""


def wine64() -> str | None:
    """The wine64 loader, or None."""
    return WINE64 if os.access(WINE64, os.X_OK) else shutil.which("wine64")


def runner(platform: str, *, wineprefix: str | Path | None = None) -> tuple[list[str], dict[str, str]]:
    """The command prefix and environment that run an executable of ``platform`` here.
    Raises :class:`ToolMissing` naming the emulator when it is absent."""
    env = dict(os.environ)
    if platform == host_platform().name:
        return [], env
    if platform == "x86_64-windows":
        wine = wine64()
        if wine is None:
            raise ToolMissing(f"running the {platform} binary needs wine64 ({WINE64}; Debian package wine64)")
        env["WINEDEBUG"] = "-all"
        if wineprefix is not None:
            env["WINEPREFIX"] = str(wineprefix)
        return [wine], env
    if platform == "aarch64-linux":
        if shutil.which(QEMU_AARCH64) is None or not Path(AARCH64_ROOT, "lib").is_dir():
            raise ToolMissing(f"running the {platform} binary needs {QEMU_AARCH64} (Debian package qemu-user) and "
                              f"the aarch64 C library in {AARCH64_ROOT} (libc6-arm64-cross)")
        return [QEMU_AARCH64, "-L", AARCH64_ROOT], env
    raise ToolMissing(f"no way known to run a {platform} binary on {host_platform().name}")


def wineserver() -> str | None:
    """The wineserver beside :func:`wine64`, or None."""
    wine = wine64()
    for name in ("wineserver64", "wineserver"):
        if wine and os.access(Path(wine).with_name(name), os.X_OK):
            return str(Path(wine).with_name(name))
    return shutil.which("wineserver")


@contextmanager
def wine_session(prefix: str | Path):
    """A wine prefix with a wineserver kept running for the ``with`` block (each run then
    starts in ~0.05 s instead of starting a server), stopped at the end. The first use of
    a new prefix creates it (~10 s)."""
    server = wineserver()
    if wine64() is None or server is None:
        raise ToolMissing(f"running the x86_64-windows binary needs wine64 ({WINE64}; Debian package wine64)")
    env = {**os.environ, "WINEPREFIX": str(prefix), "WINEDEBUG": "-all"}
    Path(prefix).mkdir(parents=True, exist_ok=True)
    subprocess.run([server, "-p"], env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL, check=True)  # it detaches itself
    try:
        # creates the prefix on first use, with the server's output nowhere
        subprocess.run([wine64(), "cmd", "/c", "exit"], env=env, stdin=subprocess.DEVNULL,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=300)
        yield Path(prefix)
    finally:
        subprocess.run([server, "-k"], env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)


def build_driver(platform: str, fmi_version: int, folder: str | Path) -> Path:
    """Compile ``platform_driver.c`` for ``platform`` and ``fmi_version`` into ``folder`` (once: an
    existing executable built from the same source is reused). Raises :class:`ToolMissing`
    when the platform's compiler is absent."""
    host = host_platform()
    p = host if platform == host.name else PLATFORMS[platform]
    compiler = _compiler(p, "cc")
    if shutil.which(compiler) is None:
        raise ToolMissing(f"building the driver for {platform} needs the compiler {compiler}")
    import hashlib

    tag = hashlib.sha256(SOURCE.read_bytes()).hexdigest()[:12]
    exe = Path(folder) / f"driver-fmi{fmi_version}-{platform}-{tag}{'.exe' if p.suffix == '.dll' else ''}"
    if exe.exists():
        return exe
    exe.parent.mkdir(parents=True, exist_ok=True)
    cmd = [compiler, "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", f"-DFMI_VERSION={fmi_version}",
           f"-I{fmi_headers_dir()}", "-o", str(exe) + ".part", str(SOURCE)]
    cmd += ["-static"] if p.suffix == ".dll" else ["-ldl"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise ModelError(f"compiling the driver failed ({' '.join(cmd)}):\n{proc.stdout}{proc.stderr}")
    os.replace(str(exe) + ".part", exe)
    return exe


@dataclass
class Unpacked:
    """An FMU unpacked for the driver: its folder, FMI version, instantiation token, value
    references by name and number of continuous states."""

    folder: Path
    fmi_version: int
    model_identifier: str
    token: str
    vr: dict[str, int]
    nx: int

    def library(self, platform: str) -> Path:
        """The binary of ``platform`` in the archive."""
        host = host_platform()
        p = host if platform == host.name else PLATFORMS[platform]
        path = self.folder / "binaries" / p.folder(self.fmi_version) / f"{self.model_identifier}{p.suffix}"
        if not path.is_file():
            raise ModelError(f"the FMU has no {platform} binary ({path.relative_to(self.folder)})")
        return path


def unpack(fmu: str | Path, folder: str | Path) -> Unpacked:
    """Unpack ``fmu`` into ``folder`` and read what the driver needs from its description."""
    import fmpy

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    d = fmpy.read_model_description(str(folder))
    interface = d.coSimulation or d.modelExchange
    return Unpacked(folder=folder, fmi_version=int(d.fmiVersion[0]), model_identifier=interface.modelIdentifier,
                    token=d.guid, vr={v.name: v.valueReference for v in d.modelVariables},
                    nx=len(d.derivatives))


def _hex(values) -> str:
    return ",".join(struct.pack(">d", float(v)).hex() for v in values)


def run(fmu: Unpacked, platform: str, *, t, u=None, inputs=(), outputs=(), params=None, mode: str = "cs",
        substeps: int = 10, repeat: int = 0, drivers: str | Path, wineprefix: str | Path | None = None, timeout: float = 600):
    """Run ``fmu``'s ``platform`` binary through the driver over the command times ``t``
    (N,) with the inputs ``u`` (N, len(inputs)) held from each to the next, the parameters
    ``params`` (name -> value) set before initialization.

    ``mode``: ``"cs"`` (one doStep per hold) or ``"me"`` (Model Exchange, RK4 with
    ``substeps`` steps per hold). Returns (N, len(outputs)) of the outputs at ``t[k]`` with
    ``u[k]`` set, as :func:`pycontrol.plant.simulate` samples them; with ``repeat > 0``
    (CS), instead the mean wall time of one doStep [us] over ``repeat`` runs.
    """
    t = np.asarray(t, dtype=float)
    u = np.zeros((t.size, 0)) if u is None else np.asarray(u, dtype=float).reshape(t.size, -1)
    exe = build_driver(platform, fmu.fmi_version, drivers)
    prefix, env = runner(platform, wineprefix=wineprefix)
    library = str(fmu.library(platform).resolve())
    if platform == "x86_64-windows":
        library = "Z:" + library.replace("/", "\\")  # wine's drive Z: is the Unix root
    vrs = [",".join(str(fmu.vr[n]) for n in names) or "-" for names in (inputs, outputs)]
    cmd = prefix + [str(exe), library, fmu.token, "cs" if mode == "cs" else f"me:{int(substeps)}", str(t.size),
                    str(fmu.nx), *vrs, ",".join(f"{fmu.vr[k]}:{_hex([v])}" for k, v in (params or {}).items()) or "-"] + ([str(int(repeat))] if repeat else [])
    stdin = "\n".join(_hex([tk, *uk]) for tk, uk in zip(t, u)) + "\n"
    # outputs into files, not pipes: a wineserver the run starts inherits them and would
    # hold them open for its 3 s of linger after the program ends
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.run(cmd, input=stdin.encode(), stdout=out, stderr=err, env=env, timeout=timeout)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read(), err.read()
    if proc.returncode != 0:
        raise ModelError(f"the {platform} driver failed ({' '.join(cmd[:3])} ...):\n{stderr[-2000:]}")
    lines = stdout.split()
    if repeat:
        return float(next(line for line in lines if line.startswith("step_us=")).split("=")[1])
    rows = [[struct.unpack(">d", bytes.fromhex(w))[0] for w in line.split(",")] for line in lines]
    return np.array(rows).reshape(t.size, len(outputs))
