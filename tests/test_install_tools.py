"""scripts/install-tools.sh finds libclang where the fmi-sim build (clang-sys 1.8.1) looks
for it, and installs or names libclang-dev when it is not there. Run on a fake root
(LIBCLANG_SEARCH_ROOT) with a fake apt-get (APT_GET) that records its arguments, so the
machine's own packages play no part: the bug this guards against took Clang's C++ library
libclang-cpp.so.14 for libclang and skipped the install."""

import os
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "install-tools.sh"


def run(root: Path, *, as_root: str, apt: Path | None = None, env_extra=None):
    env = {**os.environ, "LIBCLANG_SEARCH_ROOT": str(root), "AS_ROOT": as_root, **(env_extra or {})}
    env.pop("LIBCLANG_PATH", None)
    if apt is not None:
        env["APT_GET"] = str(apt)
    return subprocess.run(["bash", str(SCRIPT), "--libclang"], capture_output=True, text=True, env=env, timeout=60)


def fake_apt(tmp_path: Path, *, creates: str | None = None) -> tuple[Path, Path]:
    """An apt-get stand-in that logs its arguments and, on install, creates ``creates``."""
    log = tmp_path / "apt.log"
    script = tmp_path / "apt-get"
    make = f'mkdir -p "$(dirname "{creates}")" && touch "{creates}"' if creates else ":"
    script.write_text(f'#!/bin/sh\necho "$@" >> "{log}"\ncase "$1" in install) {make};; esac\n')
    script.chmod(0o755)
    return script, log


@pytest.fixture
def root(tmp_path):
    """A fake root with Clang's C++ library only (what Debian's llvm-14 packages leave)."""
    folder = tmp_path / "root"
    (folder / "usr/lib/llvm-14/lib").mkdir(parents=True)
    (folder / "usr/lib/llvm-14/lib/libclang-cpp.so.14").touch()
    (folder / "usr/lib/x86_64-linux-gnu").mkdir(parents=True)
    (folder / "usr/lib/x86_64-linux-gnu/libclang-cpp.so.14").touch()
    return folder


def test_libclang_cpp_is_not_libclang_and_a_user_is_told_the_package(root):
    proc = run(root, as_root="0")
    assert proc.returncode == 1
    assert "libclang-dev" in proc.stderr and "sudo apt-get install libclang-dev" in proc.stderr


def test_as_root_it_installs_libclang_dev(root, tmp_path):
    apt, log = fake_apt(tmp_path, creates=str(root / "usr/lib/llvm-14/lib/libclang.so"))
    proc = run(root, as_root="1", apt=apt)
    assert proc.returncode == 0, proc.stderr
    calls = log.read_text().splitlines()
    assert any(c.split()[:1] == ["install"] and "libclang-dev" in c.split() for c in calls), calls
    assert str(root / "usr/lib/llvm-14/lib/libclang.so") in proc.stdout


def test_an_install_that_leaves_no_libclang_fails_naming_it(root, tmp_path):
    apt, log = fake_apt(tmp_path)  # "installs", creates nothing
    proc = run(root, as_root="1", apt=apt)
    assert proc.returncode == 1
    assert "libclang-dev" in log.read_text() and "still not" in proc.stderr


@pytest.mark.parametrize("name", ["usr/lib/x86_64-linux-gnu/libclang-14.so.1", "usr/lib/llvm-14/lib/libclang.so.1",
                                  "usr/local/lib/libclang.so"])
def test_versioned_libclang_is_found_without_installing(root, tmp_path, name):
    (root / name).parent.mkdir(parents=True, exist_ok=True)
    (root / name).touch()
    apt, log = fake_apt(tmp_path)
    proc = run(root, as_root="1", apt=apt)
    assert proc.returncode == 0, proc.stderr
    assert str(root / name) in proc.stdout
    assert not log.exists()


def test_an_unknown_option_is_refused_naming_it_before_anything_is_installed(tmp_path):
    """A misspelt mode (``--debain``) must not fall through to the whole install."""
    apt, log = fake_apt(tmp_path)
    proc = subprocess.run(["bash", str(SCRIPT), "--debain"], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "APT_GET": str(apt), "AS_ROOT": "1"})
    assert proc.returncode == 2
    assert "'--debain'" in proc.stderr and "--debian" in proc.stderr
    assert not log.exists() and proc.stdout == ""


def test_every_missing_debian_package_goes_in_one_apt_get_call(tmp_path):
    """``--debian`` on empty fake roots (no cross tool, no libclang): a user is told every
    package in one command; as root they are installed in one apt-get call (one ``update``
    and one ``install``, not one of each per tool). valgrind and chromium are this machine's
    (``scripts/test.sh`` installed them), so they are not among them."""
    empty = tmp_path / "empty"
    empty.mkdir()
    env = {**os.environ, "CROSS_ROOT": str(empty), "LIBCLANG_SEARCH_ROOT": str(empty)}
    env.pop("LIBCLANG_PATH", None)
    packages = ["gcc-mingw-w64-x86-64", "binutils-mingw-w64-x86-64", "gcc-aarch64-linux-gnu",
                "libc6-dev-arm64-cross", "wine64", "qemu-user", "cmake", "libclang-dev"]
    proc = subprocess.run(["bash", str(SCRIPT), "--debian"], capture_output=True, text=True, timeout=60,
                          env={**env, "AS_ROOT": "0"})
    assert proc.returncode == 1 and f"sudo apt-get install {' '.join(packages)}'" in proc.stderr, proc.stderr
    apt, log = fake_apt(tmp_path)
    proc = subprocess.run(["bash", str(SCRIPT), "--debian"], capture_output=True, text=True, timeout=60,
                          env={**env, "AS_ROOT": "1", "APT_GET": str(apt)})
    assert proc.returncode == 1 and "still missing" in proc.stderr  # the fake installed nothing
    assert [c.split() for c in log.read_text().splitlines()] == [["update", "-qq"], ["install", "-y", "-qq", *packages]]
