#!/usr/bin/env bash
# fmi-sim (crates.io, pure Rust): the independent FMI importer the tests cross-check
# the FMU with. Its build needs libclang (Debian libclang-dev). Installs into .tools/.
set -euo pipefail
cd "$(dirname "$0")/.."
FMI_SIM_VERSION=0.7.0
if [ -x .tools/bin/fmi-sim ] && .tools/bin/fmi-sim --version 2>&1 | grep -q "fmi-sim $FMI_SIM_VERSION"; then
  exit 0
fi
if ! ls /usr/lib/llvm-*/lib/libclang*.so* >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libclang-dev >/dev/null
  else
    echo "fmi-sim needs libclang: run 'sudo apt-get install libclang-dev' first" >&2
    exit 1
  fi
fi
cargo install --quiet --locked fmi-sim --version "$FMI_SIM_VERSION" --root .tools
