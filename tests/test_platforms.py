"""The FMUs on three platforms (docs/platforms.md): each archive carries binaries for
x86_64-linux, x86_64-windows and aarch64-linux, and each binary is run where it runs.

* The archives: FMI 3.0 ``binaries/x86_64-linux``, ``x86_64-windows``, ``aarch64-linux``;
  FMI 2.0 ``linux64``, ``win64`` and ``aarch64-linux``; the sources, FMI 3.0's
  buildDescription.xml and FMI 2.0's ``<SourceFiles>`` stay. The Windows DLLs import only
  Windows system DLLs (KERNEL32 and the C runtime msvcrt), so they load on a bare Windows.
* A small C importer (``pycontrol/export/platform_driver.c``), built for each platform, loads
  each binary and steps it: natively, under wine64, under qemu-aarch64. The plant (both FMI
  versions; Co-Simulation, and Model Exchange through the driver's own RK4) over 2 s of
  the nominal inverse's held commands along Table 1 case 1's circle agrees with the native
  run and with :func:`pycontrol.plant.simulate` to 1e-9 rad; the controller FMU's command
  agrees with the native one to 1e-12 rad (and the native one is the Python command).
* The source FMU builds elsewhere: its own sources, compiled from the unpacked archive with
  the build description alone (fmpy's CMake build for FMI 3.0, a plain compiler command from
  FMI 2.0's ``<SourceFiles>``), give the shipped binary's results to 1e-12 rad.

The FMUs are the session's (conftest), built once; the drivers are compiled once per
session; one wine prefix with one wineserver serves every Windows run. A missing cross
compiler or emulator fails these tests under scripts/test.sh (tests/tools.py).
"""

import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from pycontrol.export import platform_driver as driver
from pycontrol.plant.fmu.build import PLATFORMS, fmi_headers_dir, host_platform, resolve_platforms
from tools import missing

ALL = ("x86_64-linux", "x86_64-windows", "aarch64-linux")
FOLDERS = {3: {"x86_64-linux": "x86_64-linux", "x86_64-windows": "x86_64-windows", "aarch64-linux": "aarch64-linux"},
           2: {"x86_64-linux": "linux64", "x86_64-windows": "win64", "aarch64-linux": "aarch64-linux"}}
SUFFIX = {"x86_64-linux": ".so", "x86_64-windows": ".dll", "aarch64-linux": ".so"}
#: Table 1 case 1's plant: small friction, the paper's parameters otherwise
CASE1 = {"D1": 0.008, "D2": 0.008, "mu1": 0.0008, "mu2": 0.0008}
SYSTEM_DLLS = {"kernel32.dll", "msvcrt.dll"}
CROSS = {p.compiler for p in PLATFORMS.values()}

if host_platform().name != "x86_64-linux":  # pragma: no cover - the tests run on x86_64 Linux
    pytest.skip("the platform tests run on an x86_64 Linux host", allow_module_level=True)


def _need_tools():
    """The cross compilers and emulators, or fail (scripts/test.sh) / skip."""
    try:
        resolve_platforms(ALL)
        driver.runner("aarch64-linux")
        driver.runner("x86_64-windows")
        if driver.wineserver() is None:
            raise driver.ToolMissing("wineserver (Debian package wine64) is missing")
    except Exception as exc:  # ModelError / ToolMissing, naming the tool
        missing(str(exc))


@pytest.fixture(scope="session")
def drivers(tmp_path_factory):
    _need_tools()
    return tmp_path_factory.mktemp("drivers")


@pytest.fixture(scope="session")
def wine(tmp_path_factory, drivers):
    """One wine prefix and wineserver for the session's Windows runs."""
    with driver.wine_session(tmp_path_factory.mktemp("wineprefix")) as prefix:
        yield prefix


@pytest.fixture(scope="session")
def commands():
    """2 s of the nominal inverse's held commands along Table 1 case 1's circle (1 ms holds),
    and the plant parameters: the case's friction, the trajectory's initial state."""
    from pycontrol.control.controllers import NominalInverse
    from pycontrol.model.dynamics import NominalModel
    from pycontrol.motion.paths import Circle
    from pycontrol.motion.trajectory import fixed_period

    trajectory = fixed_period(Circle((0.28, 0.12), 0.02), period=10.0)
    command = NominalInverse(NominalModel(CASE1, sign_smoothing=1e-3)).command(trajectory, dt=1e-3)
    n = 2001
    params = {**CASE1, **{k: float(v) for k, v in trajectory.initial_state.items()}}
    return command.t[:n], command.u[:n], params


@pytest.fixture(scope="session")
def unpacked(fmu_path, fmu2_path, tmp_path_factory):
    return {v: driver.unpack(p, tmp_path_factory.mktemp(f"unpacked{v}")) for v, p in ((3, fmu_path), (2, fmu2_path))}


@pytest.fixture(scope="session")
def controller_unpacked(small_controller, tmp_path_factory):
    return {v: driver.unpack(small_controller[2][v], tmp_path_factory.mktemp(f"controller{v}")) for v in (3, 2)}


def _runs(fmu, drivers, wine, **kw):
    return {p: driver.run(fmu, p, drivers=drivers, wineprefix=wine, **kw) for p in ALL}


@pytest.mark.parametrize("version", [3, 2])
def test_each_archive_carries_the_three_binaries_and_its_sources(fmu_path, fmu2_path, small_controller, version):
    _need_tools()
    for path, ident in (((fmu_path if version == 3 else fmu2_path), "ServoArm"),
                        (small_controller[2][version], "Controller")):
        names = set(zipfile.ZipFile(path).namelist())
        binaries = {n for n in names if n.startswith("binaries/")}
        assert binaries == {f"binaries/{FOLDERS[version][p]}/{ident}{SUFFIX[p]}" for p in ALL}
        assert f"sources/fmi{version}_wrapper.c" in names and "sources/fmu_common.c" in names
        assert ("sources/buildDescription.xml" in names) == (version == 3)
        if version == 2:
            md = ET.fromstring(zipfile.ZipFile(path).read("modelDescription.xml"))
            listed = {f.get("name") for f in md.iter("File")}
            assert listed and all(f"sources/{n}" in names for n in listed)


def test_windows_dlls_import_only_windows_system_dlls(fmu_path, fmu2_path, small_controller, tmp_path):
    _need_tools()
    objdump = shutil.which("x86_64-w64-mingw32-objdump")
    if objdump is None:
        missing("x86_64-w64-mingw32-objdump (Debian package binutils-mingw-w64-x86-64) is missing")
    for i, (path, folder, ident) in enumerate([(fmu_path, "x86_64-windows", "ServoArm"), (fmu2_path, "win64", "ServoArm"),
                                               (small_controller[2][3], "x86_64-windows", "Controller"),
                                               (small_controller[2][2], "win64", "Controller")]):
        dll = tmp_path / f"{i}.dll"
        dll.write_bytes(zipfile.ZipFile(path).read(f"binaries/{folder}/{ident}.dll"))
        text = subprocess.run([objdump, "-p", str(dll)], capture_output=True, text=True, check=True).stdout
        imported = {line.split(":", 1)[1].strip().lower() for line in text.splitlines() if "DLL Name:" in line}
        assert imported == SYSTEM_DLLS, (path.name, imported)
        assert "fmi3DoStep" in text or "fmi2DoStep" in text  # the FMI functions are exported


@pytest.mark.parametrize("mode", ["cs", "me"])
@pytest.mark.parametrize("version", [3, 2])
def test_the_plant_binaries_agree_across_platforms_and_with_simulate(unpacked, commands, drivers, wine, version,
                                                                     mode, fmu_path, fmu2_path):
    from pycontrol.plant import simulate

    t, u, params = commands
    runs = _runs(unpacked[version], drivers, wine, t=t, u=u, inputs=("u1", "u2"), outputs=("q1", "q2"),
                 params=params, mode=mode, substeps=10)
    native = runs["x86_64-linux"]
    reference = simulate(u, t=t, params=params, interface="CoSimulation",
                         fmu=fmu_path if version == 3 else fmu2_path).q
    assert np.ptp(reference, axis=0).min() > 1e-3  # the arm moves
    for platform, q in runs.items():
        assert np.abs(q - native).max() <= 1e-9, platform
        # CS: the same embedded integrator; ME: the driver's RK4 at 0.1 ms, 3e-14 rad off
        assert np.abs(q - reference).max() <= 1e-9, platform


@pytest.mark.parametrize("version", [3, 2])
def test_the_controller_command_agrees_across_platforms(small_controller, controller_unpacked, drivers, wine,
                                                        version):
    controller, quadrature, _ = small_controller
    runs = _runs(controller_unpacked[version], drivers, wine, t=quadrature.t, outputs=("u1", "u2"))
    native = runs["x86_64-linux"]
    np.testing.assert_array_equal(native, quadrature.apply().u)  # the Python command, to the bit
    for platform, u in runs.items():
        assert np.abs(u - native).max() <= 1e-12, platform


def _plain_build(folder, version):
    """The binary from the unpacked archive's sources and the file list its description gives
    (FMI 2.0's <SourceFiles>), with one plain compiler command."""
    md = ET.parse(folder / "modelDescription.xml").getroot()
    sources = [f.get("name") for f in md.find("CoSimulation").iter("File")]  # ModelExchange lists the same
    out = folder / "binaries" / FOLDERS[version]["x86_64-linux"] / "ServoArm.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-O2", f"-I{folder / 'sources'}", f"-I{fmi_headers_dir()}", "-o", str(out),
                    *[str(folder / "sources" / s) for s in sources], "-lm"], check=True, capture_output=True)


@pytest.mark.parametrize("version", [3, 2])
def test_the_source_fmu_builds_from_its_build_description(fmu_path, fmu2_path, commands, drivers, version,
                                                          tmp_path):
    t, u, params = commands
    shipped = driver.unpack(fmu_path if version == 3 else fmu2_path, tmp_path / "shipped")
    rebuilt = driver.unpack(fmu_path if version == 3 else fmu2_path, tmp_path / "rebuilt")
    shutil.rmtree(rebuilt.folder / "binaries")
    (rebuilt.folder / "binaries" / FOLDERS[version]["x86_64-linux"]).mkdir(parents=True)
    if version == 3:  # fmpy's CMake build of buildDescription.xml
        if shutil.which("cmake") is None:
            missing("cmake is missing (fmpy.build.build_platform_binary runs it)")
        from fmpy.build import build_platform_binary

        shutil.rmtree(rebuilt.folder / "binaries")
        # fmpy 0.3.32 reads the sources, not the <Library> elements: link those as CMake's
        # standard libraries (without libm the binary loads only into a process that has it)
        libraries = [lib.get("name") for lib in ET.parse(rebuilt.folder / "sources/buildDescription.xml").iter("Library")]
        assert libraries == ["m"]
        build_platform_binary(str(rebuilt.folder.resolve()),
                              cmake_options={"CMAKE_C_STANDARD_LIBRARIES:STRING": " ".join(f"-l{n}" for n in libraries)})
    else:
        _plain_build(rebuilt.folder, version)
    assert rebuilt.library("x86_64-linux").is_file()
    for mode in ("cs", "me"):
        a, b = (driver.run(f, "x86_64-linux", t=t, u=u, inputs=("u1", "u2"), outputs=("q1", "q2"), params=params,
                           mode=mode, drivers=drivers) for f in (shipped, rebuilt))
        assert np.abs(a - b).max() <= 1e-12, mode


def test_a_missing_cross_compiler_is_named(tmp_path, monkeypatch, capsys):
    from pycontrol.errors import ModelError

    which = shutil.which  # no cross compiler on this machine
    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: None if name in CROSS else which(name, *a, **k))
    assert resolve_platforms() == ("x86_64-linux",)  # the default: what the machine can build
    with pytest.raises(ModelError, match="x86_64-w64-mingw32-gcc.*gcc-mingw-w64-x86-64"):
        resolve_platforms("x86_64-linux,x86_64-windows")
    with pytest.raises(ModelError, match="unknown platform sparc-solaris"):
        resolve_platforms(["sparc-solaris"])
    from pycontrol.cli import main

    for command in (["build-fmu", "--out", str(tmp_path / "a.fmu")], ["export", "table1_case1", "--out", str(tmp_path)]):
        assert main(command + ["--platforms", "x86_64-linux,x86_64-windows", "--cache", str(tmp_path / "c")]) == 2
        assert "needs the cross compiler x86_64-w64-mingw32-gcc" in capsys.readouterr().err


def test_the_platform_set_is_part_of_the_cache_key():
    from pycontrol.plant.fmu.build import source_digest

    _need_tools()
    digests = {source_digest(platforms=p) for p in ("x86_64-linux", "x86_64-linux,aarch64-linux", ALL)}
    assert len(digests) == 3 and source_digest() == source_digest(platforms=ALL)
    assert set(PLATFORMS) == set(ALL)


def test_install_tools_names_or_installs_the_missing_cross_tools(tmp_path):
    """scripts/install-tools.sh --cross on an empty fake root (CROSS_ROOT) with a fake
    apt-get: a user is told every package; as root they are installed in one call, each
    tool then checked by its file."""
    import os

    from test_install_tools import SCRIPT, fake_apt

    root = tmp_path / "root"
    root.mkdir()
    env = {**os.environ, "CROSS_ROOT": str(root)}
    proc = subprocess.run(["bash", str(SCRIPT), "--cross"], capture_output=True, text=True,
                          env={**env, "AS_ROOT": "0"}, timeout=60)
    packages = ["gcc-mingw-w64-x86-64", "binutils-mingw-w64-x86-64", "gcc-aarch64-linux-gnu",
                "libc6-dev-arm64-cross", "wine64", "qemu-user", "cmake"]
    assert proc.returncode == 1 and f"sudo apt-get install {' '.join(packages)}" in proc.stderr
    apt, log = fake_apt(tmp_path)  # installs nothing: the check after it fails, naming the file
    proc = subprocess.run(["bash", str(SCRIPT), "--cross"], capture_output=True, text=True,
                          env={**env, "AS_ROOT": "1", "APT_GET": str(apt)}, timeout=60)
    assert proc.returncode == 1 and "x86_64-w64-mingw32-gcc is still missing" in proc.stderr
    assert ["install", "-y", "-qq", *packages] in [c.split() for c in log.read_text().splitlines()]
