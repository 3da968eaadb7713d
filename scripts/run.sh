#!/usr/bin/env bash
# The main job on its default, from a fresh clone: set-up, then the Table 1 reproduction
# (with Fig. 9 and the mismatched plant): report in results/table1/ (see README).
# Trained networks are cached (~/.cache/pycontrol, or $PYCONTROL_CACHE): a rerun reuses them.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
echo "run: pycontrol table1 --out results/table1/table1.json $*"
exec .venv/bin/pycontrol table1 --out results/table1/table1.json "$@"
