#!/usr/bin/env bash
# The test suite's tools outside Python, each installed when missing, each checked by the
# exact file or command the tests and builds use:
#   valgrind (Debian)            the FMU leak test (tests/test_fmu_robustness.py)
#   fmi-sim 0.7.0 (crates.io)    the independent FMI importer (tests/test_fmu_importers.py),
#                                built into .tools/bin; its build (bindgen, through clang-sys
#                                1.8) loads libclang, from Debian's libclang-dev
# As root, missing Debian packages are installed with apt-get; otherwise the script stops
# at once and names the package to install. Safe to run again.
#
#   bash scripts/install-tools.sh               everything above
#   bash scripts/install-tools.sh --libclang    only the libclang step (tested by
#                                               tests/test_install_tools.py)
# Overrides, for that test: LIBCLANG_SEARCH_ROOT (a folder standing for /), APT_GET (the
# apt-get command), AS_ROOT (1 or 0 instead of asking id -u).
set -euo pipefail
cd "$(dirname "$0")/.."
FMI_SIM_VERSION=0.7.0
APT_GET=${APT_GET:-apt-get}
AS_ROOT=${AS_ROOT:-$([ "$(id -u)" = 0 ] && echo 1 || echo 0)}

say() { echo "install-tools: $*"; }

apt_install() {  # apt_install PACKAGE WHAT-NEEDS-IT
  if [ "$AS_ROOT" = 1 ]; then
    say "installing Debian package $1 (for $2)"
    "$APT_GET" update -qq >/dev/null
    DEBIAN_FRONTEND=noninteractive "$APT_GET" install -y -qq "$1" >/dev/null
  else
    echo "install-tools: $2 needs the Debian package $1: run 'sudo apt-get install $1', then this script again" >&2
    exit 1
  fi
}

# The libclang shared libraries clang-sys 1.8.1 (build/dynamic.rs, build/common.rs) loads
# at run time on Linux: in LIBCLANG_PATH if set, else in `llvm-config --prefix`/{bin,lib,lib64}
# and /usr/local/llvm*/lib*, /usr/local/lib*/*/*, /usr/local/lib*/*, /usr/local/lib*,
# /usr/lib*/*/*, /usr/lib*/*, /usr/lib*, files named libclang.so, libclang-*.so,
# libclang.so.*, libclang-*.so.*, never one whose name contains "-cpp." (libclang-cpp.so.14
# is Clang's C++ library, not libclang).
find_libclang() {
  local root=${LIBCLANG_SEARCH_ROOT:-}
  local dirs=()
  if [ -n "${LIBCLANG_PATH:-}" ] && [ -z "$root" ]; then
    dirs=("$LIBCLANG_PATH")
  else
    if [ -z "$root" ] && command -v llvm-config >/dev/null 2>&1; then
      local prefix
      prefix=$(llvm-config --prefix)
      dirs+=("$prefix/bin" "$prefix/lib" "$prefix/lib64")
    fi
    local pattern
    for pattern in /usr/local/llvm*/lib* /usr/local/lib*/*/* /usr/local/lib*/* /usr/local/lib* \
                   /usr/lib*/*/* /usr/lib*/* /usr/lib*; do
      dirs+=("$root"$pattern)
    done
  fi
  local dir file
  for dir in "${dirs[@]}"; do
    [ -d "$dir" ] || continue
    for file in "$dir"/libclang.so "$dir"/libclang-*.so "$dir"/libclang.so.* "$dir"/libclang-*.so.*; do
      case "$(basename "$file")" in *-cpp.*) continue ;; esac
      if [ -e "$file" ]; then
        echo "$file"
        return 0
      fi
    done
  done
  return 1
}

ensure_libclang() {
  local found
  if found=$(find_libclang); then
    say "libclang for the fmi-sim build: $found"
    return 0
  fi
  apt_install libclang-dev "the fmi-sim build (bindgen loads libclang)"
  if ! found=$(find_libclang); then
    echo "install-tools: libclang is still not where clang-sys looks after installing libclang-dev" \
         "(set LIBCLANG_PATH to the folder holding libclang.so)" >&2
    exit 1
  fi
  say "libclang for the fmi-sim build: $found"
}

if [ "${1:-}" = "--libclang" ]; then
  ensure_libclang
  exit 0
fi

if command -v valgrind >/dev/null 2>&1; then
  say "valgrind: $(command -v valgrind)"
else
  apt_install valgrind "the FMU leak test"
fi
command -v cc >/dev/null 2>&1 || apt_install gcc "building the FMUs"

# fmi-sim 0.7.0 prints its version on stderr, as an error (exit code 1): read the text only,
# or pipefail fails the check whatever it printed
fmi_sim_version() { .tools/bin/fmi-sim --version 2>&1 || true; }
if [ -x .tools/bin/fmi-sim ] && fmi_sim_version | grep -q "fmi-sim $FMI_SIM_VERSION"; then
  say "fmi-sim $FMI_SIM_VERSION: .tools/bin/fmi-sim"
  exit 0
fi
command -v cargo >/dev/null 2>&1 || { echo "install-tools: building fmi-sim needs cargo (Rust, https://rustup.rs)" >&2; exit 1; }
ensure_libclang
say "building fmi-sim $FMI_SIM_VERSION from crates.io into .tools/ (a few minutes, once)"
cargo install --quiet --locked fmi-sim --version "$FMI_SIM_VERSION" --root .tools
fmi_sim_version | grep -q "fmi-sim $FMI_SIM_VERSION" \
  || { echo "install-tools: .tools/bin/fmi-sim does not report version $FMI_SIM_VERSION" >&2; exit 1; }
say "fmi-sim $FMI_SIM_VERSION: .tools/bin/fmi-sim"
