"""The FMI 2.0 FMUs in FMI Library, the parser inside libcosim (libcosimpy 0.0.6), PyFMI and
OMSimulator: it reads the plant's and the controller's modelDescription.xml without one
``[error]`` line in its log.

FMI Library (the version libcosimpy 0.0.6 carries, before 3.0a4) logs ``Start attribute is
required for this causality, variability and initial combination`` for an explicit
independent variable, which FMI 2.0 (section 2.2.7) forbids a start value; the FMI 2.0
descriptions therefore leave the independent variable implicit (``time`` [s], as the
standard allows; :mod:`pycontrol.plant.fmu.description`). The last test puts it back, as the
descriptions had it, and sees the error: the check below does see FMI Library's errors.

libcosim logs through its C++ logger to the process's standard output, so each load runs in
a subprocess whose output is read.
"""

import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile

LOAD = """
import sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimSlave import CosimLocalSlave

log_output_level(CosimLogLevel.INFO)
execution = CosimExecution.from_step_size(step_size=1_000_000)
for i, path in enumerate(sys.argv[1:]):
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=path, instance_name=f"fmu{i}"))
    print(f"loaded {path} as slave {index}", flush=True)
"""


def _fmi_library_log(*paths) -> list[str]:
    """FMI Library's (libcosim's) log lines of loading the FMUs ``paths``, each checked loaded."""
    proc = subprocess.run([sys.executable, "-c", LOAD, *map(str, paths)], capture_output=True, text=True, timeout=120)
    lines = (proc.stdout + proc.stderr).splitlines()
    assert proc.returncode == 0, "\n".join(lines)
    for i, path in enumerate(paths):
        assert f"loaded {path} as slave {i}" in lines, "\n".join(lines)
    return lines


def test_fmi_library_reads_the_fmi2_plant_and_controller_without_errors(fmu2_path, small_controller):
    controller = small_controller[2][2]
    lines = _fmi_library_log(fmu2_path, controller)
    assert any("FMI Library" in line for line in lines)  # its log is the one read
    errors = [line for line in lines if "[error]" in line]
    assert errors == []


def test_the_check_sees_fmi_library_s_error_on_an_explicit_independent_variable(fmu2_path, tmp_path):
    with zipfile.ZipFile(fmu2_path) as z:
        members = {name: z.read(name) for name in z.namelist()}
    root = ET.fromstring(members["modelDescription.xml"])
    for e in root.iter():  # every index one further on, the time first
        for key in ("index", "derivative"):
            if key in e.attrib:
                e.set(key, str(int(e.get(key)) + 1))
        if e.get("dependencies"):
            e.set("dependencies", " ".join(str(int(k) + 1) for k in e.get("dependencies").split()))
    time = ET.Element("ScalarVariable", name="time", valueReference="0", causality="independent",
                      variability="continuous", description="Simulation time")
    ET.SubElement(time, "Real", declaredType="Time")
    root.find("ModelVariables").insert(0, time)
    members["modelDescription.xml"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    explicit = tmp_path / "explicit-time.fmu"
    with zipfile.ZipFile(explicit, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    errors = [line for line in _fmi_library_log(explicit) if "[error]" in line]
    assert errors and all("Start attribute is required" in line for line in errors), errors

