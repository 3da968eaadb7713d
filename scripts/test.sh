#!/usr/bin/env bash
# The whole test suite, from a fresh clone: set-up, the tools the tests use outside Python
# (valgrind, the fmi-sim importer built from crates.io), then pytest. Extra arguments go
# to pytest. A missing tool stops the run here, by name; no test skips for want of one.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/install-tools.sh
export PATH="$PWD/.tools/bin:$PATH"
export FMI_SIM="$PWD/.tools/bin/fmi-sim"
export PYCONTROL_REQUIRE_TOOLS=1  # tests fail, rather than skip, when a tool is missing
echo "test: pytest on 2 workers"
# loadgroup: tests marked xdist_group(name) run on one worker (those training the same
# networks, tests/tools.py: shared_training); the others go wherever a worker is free
exec .venv/bin/python -m pytest -n 2 --dist loadgroup "$@"
