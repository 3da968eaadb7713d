"""The FMUs survive their importer: random FMI call sequences with random values through both
FMI versions of the plant and of a controller FMU, under AddressSanitizer,
UndefinedBehaviorSanitizer and LeakSanitizer (issue 12).

``tests/fmu_fuzz_harness.c`` (its header says what it draws) is compiled with the FMU's own
C sources, taken from the archive (``sources/``: front end, shared core code, the plant's
model core or the controller's core, CasADi's generated code and the controller's table), with ``gcc -fsanitize=address,undefined -fno-sanitize-recover=undefined``: an invalid
access, undefined behaviour or a leak ends the run with a report and a non-zero exit code.
The harness itself checks that every status is an FMI status and that every error status
comes with a logged error message. Seeded: the same seed gives the same sequences.

Two canaries show the sanitizers are live on this machine: a deliberate leak must be
reported by LeakSanitizer and a read past a heap block by the sanitizers. And the harness
finds what it is for: with the core's guard against absurd sizes removed (``MAX_ARRAY``
set to SIZE_MAX, tried by hand), the same seed ends in an AddressSanitizer
stack-buffer-overflow report in ``core_derivative_product``.

The sanitizer runtimes (libasan, libubsan) ship with Debian's gcc (libgcc-12-dev depends on
them); gcc is on every machine of the project.
"""

import re
import shutil
import subprocess
import zipfile

import pytest

from pycontrol.plant.fmu.build import fmi_headers_dir

HARNESS = __file__.replace("test_fmu_fuzz.py", "fmu_fuzz_harness.c")
SEED, SEQUENCES, CALLS = 12, 10000, 60
SANITIZERS = ["-fsanitize=address,undefined", "-fno-sanitize-recover=undefined", "-fno-omit-frame-pointer"]
REPORT = re.compile(r"ERROR: (AddressSanitizer|LeakSanitizer)|runtime error:")


@pytest.fixture(scope="module")
def fuzzer(request, tmp_path_factory):
    """Build the harness for an FMU (the plant's or a controller's, told by its sources) and
    one FMI version; returns the executable."""
    cache = {}

    def build(fmu_path, version):
        if (fmu_path, version) in cache:
            return cache[fmu_path, version]
        cc = shutil.which("gcc")
        if cc is None:
            pytest.fail("gcc is needed for the sanitizer build")
        work = tmp_path_factory.mktemp(f"fuzz{version}")
        with zipfile.ZipFile(fmu_path) as z:
            z.extractall(work)
        src = work / "sources"
        if (src / "controller_core.c").exists():
            core = ["controller_core.c", "controller_functions.c", "controller_table.c"]
            info = ['-DINFO_HEADER="controller_info.h"']
        else:
            core, info = ["model_core.c", "model_functions.c"], []
        exe = work / "fuzz"
        cmd = [cc, "-std=c99", "-g", "-O1", *SANITIZERS, f"-DFMI_VERSION={version}", *info, f"-I{fmi_headers_dir()}",
               f"-I{src}", HARNESS, str(src / f"fmi{version}_wrapper.c"), str(src / "fmu_common.c"),
               *(str(src / name) for name in core), "-lm", "-o", str(exe)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-3000:]
        cache[fmu_path, version] = exe
        return exe

    return build


def _run(exe) -> dict:
    """Run the harness on the seeded sequences; checks no sanitizer report and no silent
    error; returns its figures."""
    proc = subprocess.run([str(exe), str(SEED), str(SEQUENCES), str(CALLS)], capture_output=True, text=True,
                          timeout=600, env={"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0",
                                            "UBSAN_OPTIONS": "print_stacktrace=1"})
    report = REPORT.search(proc.stderr)
    print(proc.stdout.strip(), "| sanitizers:", "no report" if report is None and not proc.stderr.strip()
          else proc.stderr[-2000:])
    assert proc.returncode == 0, proc.stdout + proc.stderr[-4000:]
    assert report is None and not proc.stderr.strip(), proc.stderr[-4000:]
    figures = {k: int(v) for k, v in re.findall(r"(\w+) (\d+)", proc.stdout)}
    assert figures["sequences"] == SEQUENCES and figures["calls"] > SEQUENCES * CALLS // 3
    assert figures["message"] == 0  # "errors without a logged message 0"
    return figures


def test_sanitizers_are_live(fuzzer, fmu_path):
    exe = fuzzer(fmu_path, 3)
    leak = subprocess.run([str(exe), "canary-leak"], capture_output=True, text=True, timeout=60)
    assert leak.returncode != 0 and "LeakSanitizer: detected memory leaks" in leak.stderr, leak.stderr[-2000:]
    overflow = subprocess.run([str(exe), "canary-overflow"], capture_output=True, text=True, timeout=60)
    assert overflow.returncode != 0 and REPORT.search(overflow.stderr), overflow.stderr[-2000:]
    print("canaries: LeakSanitizer reported the leak; the read past a heap block was reported:",
          REPORT.search(overflow.stderr).group(0))


def test_random_call_sequences_neither_crash_nor_leak(fuzzer, any_fmu_path, fmi_version):
    figures = _run(fuzzer(any_fmu_path, fmi_version))
    assert figures["calls"] > SEQUENCES * CALLS // 2
    # the sequences went deep: steps taken, results and refusals both plentiful
    assert figures["taken"] > 1000 and figures["OK"] > 0.1 * figures["calls"] and figures["Error"] > 0


@pytest.mark.parametrize("version", [3, 2], ids=["fmi3", "fmi2"])
def test_random_call_sequences_through_the_controller_fmu(fuzzer, small_controller, version):
    """The controller FMU's core (controller_core.c) through the same front ends: half the
    sequences ask for Model Exchange, which it refuses at instantiation; the others step
    it with good and bad times and sizes, read and try to set its variables, keep states."""
    figures = _run(fuzzer(small_controller[2][version], version))
    assert figures["instantiations"] > 0.4 * SEQUENCES  # Model Exchange and wrong tokens refused
    assert figures["taken"] > 1000 and figures["OK"] > 0.1 * figures["calls"] and figures["Error"] > 0
