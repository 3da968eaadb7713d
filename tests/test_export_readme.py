"""The export folder says how to run it (issue 22): README.txt gives the stop time and the
step export.json records, and its fmpy and libcosim snippets run as written from the
folder, libcosim quiet (its log level set: no info or debug lines)."""

import json
import re
import subprocess
import sys

from pycontrol.cli import main

SCENARIO = """\
[path]
kind = "circle"
centre = [0.28, 0.12]
radius = 0.02
[timing]
law = "fixed_period"
period = 1.0
[controllers]
compare = ["nominal"]
"""


def test_readme_txt_gives_stop_time_step_and_runnable_snippets(tmp_path, capsys):
    (tmp_path / "circle.toml").write_text(SCENARIO)
    out = tmp_path / "export"
    assert main(["export", str(tmp_path / "circle.toml"), "--controller", "nominal", "--out", str(out)]) == 0
    capsys.readouterr()
    text = (out / "README.txt").read_text()
    manifest = json.loads((out / "export.json").read_text())
    assert f"Stop time: {manifest['stop_time_s']!r} s" in text and f"Step: {manifest['hold_s']!r} s" in text
    assert manifest["stop_time_s"] == 1.0 and manifest["hold_s"] == 1e-3
    snippets = re.findall(r"\n\n((?:    .*\n)+)", text)
    assert len(snippets) == 2, snippets
    fmpy_code, cosim_code = ("\n".join(line[4:] for line in s.splitlines()) for s in snippets)
    assert "stop_time=1.0, step_size=0.001" in fmpy_code and "target_time=1000000000" in cosim_code
    for code in (fmpy_code, cosim_code):
        proc = subprocess.run([sys.executable, "-c", code], cwd=out, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-3000:]
        q = [float(v) for v in re.findall(r"-?\d+\.\d+(?:e-?\d+)?", proc.stdout)]
        assert q and all(abs(v) < 4 for v in q), proc.stdout
        if code is cosim_code:
            noisy = [line for line in proc.stdout.splitlines() + proc.stderr.splitlines()
                     if re.search(r"\[(info|debug|trace)\]", line, re.I)]
            assert noisy == [], noisy
