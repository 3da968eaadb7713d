"""The FMU survives its importer: random FMI call sequences with random values through both
FMI versions, under AddressSanitizer, UndefinedBehaviorSanitizer and LeakSanitizer (issue 12).

``tests/fmu_fuzz_harness.c`` (its header says what it draws) is compiled with the FMU's own
C sources, taken from the archive (``sources/``: front end, model core, CasADi's generated
code), with ``gcc -fsanitize=address,undefined -fno-sanitize-recover=undefined``: an invalid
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
    """Build the harness for one FMI version; returns a function running it."""
    cache = {}

    def build(fmu_path, version):
        if version in cache:
            return cache[version]
        cc = shutil.which("gcc")
        if cc is None:
            pytest.fail("gcc is needed for the sanitizer build")
        work = tmp_path_factory.mktemp(f"fuzz{version}")
        with zipfile.ZipFile(fmu_path) as z:
            z.extractall(work)
        src = work / "sources"
        exe = work / "fuzz"
        cmd = [cc, "-std=c99", "-g", "-O1", *SANITIZERS, f"-DFMI_VERSION={version}", f"-I{fmi_headers_dir()}",
               f"-I{src}", HARNESS, str(src / f"fmi{version}_wrapper.c"), str(src / "model_core.c"),
               str(src / "model_functions.c"), "-lm", "-o", str(exe)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-3000:]
        cache[version] = exe
        return exe

    return build


def test_sanitizers_are_live(fuzzer, fmu_path):
    exe = fuzzer(fmu_path, 3)
    leak = subprocess.run([str(exe), "canary-leak"], capture_output=True, text=True, timeout=60)
    assert leak.returncode != 0 and "LeakSanitizer: detected memory leaks" in leak.stderr, leak.stderr[-2000:]
    overflow = subprocess.run([str(exe), "canary-overflow"], capture_output=True, text=True, timeout=60)
    assert overflow.returncode != 0 and REPORT.search(overflow.stderr), overflow.stderr[-2000:]
    print("canaries: LeakSanitizer reported the leak; the read past a heap block was reported:",
          REPORT.search(overflow.stderr).group(0))


def test_random_call_sequences_neither_crash_nor_leak(fuzzer, any_fmu_path, fmi_version):
    exe = fuzzer(any_fmu_path, fmi_version)
    proc = subprocess.run([str(exe), str(SEED), str(SEQUENCES), str(CALLS)], capture_output=True, text=True,
                          timeout=600, env={"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0",
                                            "UBSAN_OPTIONS": "print_stacktrace=1"})
    report = REPORT.search(proc.stderr)
    print(proc.stdout.strip(), "| sanitizers:", "no report" if report is None and not proc.stderr.strip()
          else proc.stderr[-2000:])
    assert proc.returncode == 0, proc.stdout + proc.stderr[-4000:]
    assert report is None and not proc.stderr.strip(), proc.stderr[-4000:]
    figures = {k: int(v) for k, v in re.findall(r"(\w+) (\d+)", proc.stdout)}
    assert figures["sequences"] == SEQUENCES and figures["calls"] > SEQUENCES * CALLS // 2
    assert figures["message"] == 0  # "errors without a logged message 0"
    # the sequences went deep: steps taken, results and refusals both plentiful
    assert figures["taken"] > 1000 and figures["OK"] > 0.1 * figures["calls"] and figures["Error"] > 0
