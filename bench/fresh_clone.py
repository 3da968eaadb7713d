"""What a new user waits for: the first install, from a bare Debian 12 and a fresh clone,
then the test suite.

Run as root from the repository root (a full run takes as long as the first install and
the suite together, and ~5 GB of disk for a while; it needs ``mmdebstrap``, which it
installs with apt-get when missing)::

    .venv/bin/python bench/fresh_clone.py [--quick] [--json PATH] [--mirror URL]

A full run measures, one after another, with nothing cached:

1. ``debian_s``: ``scripts/install-tools.sh --debian``, the script itself, run in a bare
   Debian 12 made by ``mmdebstrap`` (variant ``apt``) with only what the README asks for:
   Python 3.11 with venv, gcc, git. It downloads every package from the mirror and
   installs it (``debian_packages`` packages, ``debian_mb`` MB installed). Making that
   Debian is not counted.
2. ``setup_s``: ``scripts/setup.sh`` on a clone of HEAD, with pip's cache off (every wheel
   from the registry), building the plant FMUs.
3. ``fmi_sim_s``: ``scripts/install-tools.sh`` on that clone, with an empty ``CARGO_HOME``
   (fmi-sim's crates downloaded from crates.io and compiled). The Debian packages are this
   machine's, installed already, so they are only checked.
4. ``suite_s``: ``scripts/test.sh`` there, with an empty pycontrol cache (every network
   trained anew). ``pytest_s`` is pytest's own figure, which the 10-minute budget is for.

``first_install_s`` is the sum of the first three.

``--quick`` (CI's smoke run): clone HEAD and run ``scripts/install-tools.sh --debian`` in
the clone, on this machine, where it only checks what the suite's tools left installed.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import _record  # noqa: E402

#: What the README asks of a machine before its two commands: Python 3.11 (with venv), a C
#: compiler, and git to clone.
PREREQUISITES = "python3,python3-venv,gcc,git,ca-certificates"
SUITE = "bookworm"
MIRROR = "http://deb.debian.org/debian"
#: pytest's last line, e.g. "==== 737 passed, 2 warnings in 534.93s (0:08:54) ===="
PYTEST_SUMMARY = re.compile(r"(\d+) passed.*? in ([\d.]+)s")


def timed(name: str, command: list[str], *, cwd: Path, env: dict, log: Path) -> float:
    """Run ``command``, its output into ``log``; the wall time [s], or exit naming the step."""
    print(f"{name}: {' '.join(command)}", flush=True)
    began = time.perf_counter()
    with log.open("w") as out:
        proc = subprocess.run(command, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT)
    seconds = time.perf_counter() - began
    if proc.returncode != 0:
        raise SystemExit(f"fresh_clone: step {name} failed (exit {proc.returncode}); the end of {log}:\n"
                         + log.read_text()[-3000:])
    print(f"{name}: {seconds:.1f} s", flush=True)
    return seconds


def clone(work: Path) -> Path:
    """A clone of this repository's HEAD in ``work``."""
    target = work / "pycontrol"
    subprocess.run(["git", "clone", "--quiet", str(ROOT), str(target)], check=True)
    return target


def installed(root: Path) -> tuple[int, float]:
    """The packages installed in the Debian at ``root``: their number and size [MB]."""
    listing = subprocess.run(["chroot", str(root), "dpkg-query", "-W", "-f", "${Installed-Size}\n"],
                             capture_output=True, text=True, check=True).stdout.split()
    return len(listing), sum(int(kib) for kib in listing if kib) / 1024


def bare_debian(work: Path, *, mirror: str) -> Path:
    """A Debian 12 in ``work/debian`` with :data:`PREREQUISITES` only, resolving names as
    this machine does (its ``/etc/hosts``)."""
    if shutil.which("mmdebstrap") is None:
        print("fresh_clone: installing mmdebstrap", flush=True)
        subprocess.run(["apt-get", "update", "-qq"], check=True)
        subprocess.run(["apt-get", "install", "-y", "-qq", "mmdebstrap"], check=True,
                       env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"})
    root = work / "debian"
    subprocess.run(["mmdebstrap", "--quiet", "--mode=root", "--variant=apt", f"--include={PREREQUISITES}",
                    SUITE, str(root), mirror], check=True)
    shutil.copy("/etc/hosts", root / "etc" / "hosts")
    return root


def debian_install(root: Path, script: Path, *, log: Path) -> dict:
    """``install-tools.sh --debian`` run inside the Debian at ``root``: seconds, packages, MB."""
    inside = root / "opt" / "pycontrol" / "scripts"
    inside.mkdir(parents=True)
    shutil.copy(script, inside / script.name)
    before = installed(root)
    proc_dir = root / "proc"
    subprocess.run(["mount", "-t", "proc", "proc", str(proc_dir)], check=True)
    try:
        seconds = timed("debian", ["chroot", str(root), "/bin/bash", f"/opt/pycontrol/scripts/{script.name}",
                                   "--debian"], cwd=ROOT, env={"PATH": "/usr/sbin:/usr/bin:/sbin:/bin"}, log=log)
    finally:
        subprocess.run(["umount", str(proc_dir)], check=True)
    after = installed(root)
    return {"debian_s": seconds, "debian_packages": after[0] - before[0], "debian_mb": after[1] - before[1]}


def remove(root: Path) -> None:
    """Delete the chroot at ``root``, never through a file system still mounted in it."""
    points = [Path(line.split()[1]) for line in Path("/proc/mounts").read_text().splitlines()]
    mounted = [str(point) for point in points if point == root or root in point.parents]
    if mounted:
        raise SystemExit(f"fresh_clone: {mounted} still mounted: not deleting {root}")
    shutil.rmtree(root)


def full(work: Path, *, mirror: str) -> tuple[dict, Path]:
    """The four steps of the module's docstring, on a chroot and a clone in ``work``: the
    figures, and the clone they measured."""
    logs = work / "logs"
    logs.mkdir()
    repo = clone(work)
    try:
        debian = bare_debian(work, mirror=mirror)
        figures = debian_install(debian, repo / "scripts" / "install-tools.sh", log=logs / "debian.log")
    finally:
        if (work / "debian").exists():
            remove(work / "debian")  # 4.5 GB, before the suite runs
    env = {**os.environ, "PIP_NO_CACHE_DIR": "1", "CARGO_HOME": str(work / "cargo"),
           "PYCONTROL_CACHE": str(work / "cache")}
    env.pop("VIRTUAL_ENV", None)
    figures["setup_s"] = timed("setup", ["bash", "scripts/setup.sh"], cwd=repo, env=env, log=logs / "setup.log")
    figures["fmi_sim_s"] = timed("fmi_sim", ["bash", "scripts/install-tools.sh"], cwd=repo, env=env,
                                 log=logs / "fmi_sim.log")
    figures["suite_s"] = timed("suite", ["bash", "scripts/test.sh"], cwd=repo, env=env, log=logs / "suite.log")
    summary = PYTEST_SUMMARY.findall((logs / "suite.log").read_text())
    if not summary:
        raise SystemExit(f"fresh_clone: no pytest summary line in {logs / 'suite.log'}")
    figures["tests_passed"], figures["pytest_s"] = int(summary[-1][0]), float(summary[-1][1])
    figures["first_install_s"] = figures["debian_s"] + figures["setup_s"] + figures["fmi_sim_s"]
    return figures, repo


def quick(work: Path) -> tuple[dict, Path]:
    """The check-only run of the module's docstring: its figures and the clone."""
    repo = clone(work)
    seconds = timed("debian", ["bash", "scripts/install-tools.sh", "--debian"], cwd=repo, env=dict(os.environ),
                    log=work / "debian.log")
    return {"debian_s": seconds, "first_install_s": seconds}, repo


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a smoke run: the Debian check on a clone only")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")
    parser.add_argument("--mirror", default=MIRROR, help=f"the Debian mirror of the bare Debian (default {MIRROR})")
    args = parser.parse_args()
    if not args.quick and os.geteuid() != 0:
        raise SystemExit("fresh_clone: a full run makes a Debian chroot and installs into it: run it as root "
                         "(--quick needs neither)")
    work = Path(tempfile.mkdtemp(prefix="fresh-clone-"))
    figures, repo = quick(work) if args.quick else full(work, mirror=args.mirror)
    _record.write("fresh_clone", figures, path=args.json, quick=args.quick, measured=repo)
    shutil.rmtree(work)  # kept when a step failed: its log is there
    print("fresh_clone: " + " ".join(f"{key}={value:.4g}" if isinstance(value, float) else f"{key}={value}"
                                     for key, value in sorted(figures.items())))


if __name__ == "__main__":
    main()
