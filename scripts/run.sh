#!/usr/bin/env bash
# The main job on its default, from a fresh clone: set-up, then the plant validation
# report (FMU Model Exchange and Co-Simulation against the Modelica reference).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/pycontrol check-plant "$@"
