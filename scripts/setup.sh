#!/usr/bin/env bash
# Set up everything the project needs on a fresh machine, idempotently:
#   .venv/ with the pinned package and its test extras, and the plant FMUs built from the
#   Modelica source: fmus/ServoArm.fmu (FMI 3.0) and fmus/ServoArm-fmi2.fmu (FMI 2.0).
#   Safe to run again; it only does what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null 2>&1 || PY=python3
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp=.venv/.installed-$(sha256sum pyproject.toml | cut -c1-16)
if [ ! -f "$stamp" ]; then
  .venv/bin/python -m pip install --quiet --upgrade pip
  .venv/bin/python -m pip install --quiet -e '.[test]'
  rm -f .venv/.installed-*
  touch "$stamp"
fi
.venv/bin/python -m pycontrol build-fmu --out fmus/ServoArm.fmu --if-stale
.venv/bin/python -m pycontrol build-fmu --fmi-version 2 --out fmus/ServoArm-fmi2.fmu --if-stale
