#!/usr/bin/env bash
# The test suite's outside tools, each installed only if missing:
#   fmi-sim (crates.io, pure Rust): the independent FMI importer the tests cross-check the
#     FMU with; its build needs libclang (Debian libclang-dev). Installed into .tools/.
#   valgrind (Debian): the FMU leak test (tests/test_fmu_robustness.py).
set -euo pipefail
cd "$(dirname "$0")/.."
FMI_SIM_VERSION=0.7.0

apt_install() {  # apt_install PACKAGE WHY
  if [ "$(id -u)" = 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$1" >/dev/null
  else
    echo "$2 needs $1: run 'sudo apt-get install $1' first" >&2
    exit 1
  fi
}

command -v valgrind >/dev/null 2>&1 || apt_install valgrind "the FMU leak test"
# fmi-sim 0.7.0 prints its version on stderr
if [ -x .tools/bin/fmi-sim ] && .tools/bin/fmi-sim --version 2>&1 | grep -q "fmi-sim $FMI_SIM_VERSION"; then
  exit 0
fi
ls /usr/lib/llvm-*/lib/libclang*.so* >/dev/null 2>&1 || apt_install libclang-dev "fmi-sim"
cargo install --quiet --locked fmi-sim --version "$FMI_SIM_VERSION" --root .tools
