#!/usr/bin/env bash
# Set up everything the project needs on a fresh machine, idempotently, a line per step:
#   .venv/ with the pinned package (editable) and its test extras, and the plant FMUs built
#   from the Modelica source: fmus/ServoArm.fmu (FMI 3.0) and fmus/ServoArm-fmi2.fmu (FMI 2.0).
#   Safe to run again; it only does what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
say() { echo "setup: $*"; }
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null 2>&1 || PY=python3
"$PY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' \
  || { echo "setup: needs Python 3.11 (found $("$PY" --version 2>&1)); set PYTHON=/path/to/python3.11" >&2; exit 1; }
command -v cc >/dev/null 2>&1 || { echo "setup: needs a C compiler (cc) to build the plant FMU" >&2; exit 1; }
if [ ! -x .venv/bin/python ]; then
  say "creating .venv ($("$PY" --version))"
  "$PY" -m venv .venv
fi
stamp=.venv/.installed-$(sha256sum pyproject.toml | cut -c1-16)
if [ -f "$stamp" ]; then
  say "pinned dependencies already installed in .venv"
else
  say "installing pycontrol and its pinned dependencies into .venv (log: .venv/install.log)"
  if ! { .venv/bin/python -m pip install --upgrade pip \
         && .venv/bin/python -m pip install -e '.[test]'; } > .venv/install.log 2>&1; then
    tail -n 40 .venv/install.log >&2
    echo "setup: installing failed; the whole log is .venv/install.log" >&2
    exit 1
  fi
  rm -f .venv/.installed-*
  touch "$stamp"
fi
say "plant FMU (FMI 3.0): $(.venv/bin/pycontrol build-fmu --out fmus/ServoArm.fmu 2>&1 | tail -n 1)"
say "plant FMU (FMI 2.0): $(.venv/bin/pycontrol build-fmu --fmi-version 2 --out fmus/ServoArm-fmi2.fmu 2>&1 | tail -n 1)"
