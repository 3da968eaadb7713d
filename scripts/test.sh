#!/usr/bin/env bash
# The whole test suite, from a fresh clone: set-up, the second FMI importer (fmi-sim,
# built from crates.io), then pytest. Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/install-fmi-sim.sh
export PATH="$PWD/.tools/bin:$PATH"
export FMI_SIM="$PWD/.tools/bin/fmi-sim"  # installed above: the importer tests must not skip
exec .venv/bin/python -m pytest -n 2 "$@"
