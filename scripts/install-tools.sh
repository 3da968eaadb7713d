#!/usr/bin/env bash
# The test suite's tools outside Python, each installed when missing, each checked by the
# exact file or command the tests and builds use:
#   valgrind (Debian)            the FMU leak test (tests/test_fmu_robustness.py)
#   chromium (Debian)            the report pages opened in a real browser, headless, driven
#                                by playwright (tests/test_report_page.py): /usr/bin/chromium
#   fmi-sim 0.7.0 (crates.io)    the independent FMI importer (tests/test_fmu_importers.py),
#                                built into .tools/bin; its build (bindgen, through clang-sys
#                                1.8) loads libclang, from Debian's libclang-dev
#   the cross tools (Debian)     the FMUs' Windows and ARM binaries (pycontrol build-fmu,
#                                pycontrol export) and running them (tests/test_platforms.py):
#                                MinGW-w64 and its objdump, the aarch64 cross gcc and C library,
#                                wine64, qemu-user; cmake (fmpy's build from the FMU's sources)
# As root, the missing Debian packages are installed in one apt-get call; otherwise the script stops
# at once and names the package to install. Safe to run again.
#
#   bash scripts/install-tools.sh               everything above
#   bash scripts/install-tools.sh --libclang    only the libclang step (tested by
#                                               tests/test_install_tools.py)
#   bash scripts/install-tools.sh --cross       only the cross tools (tested there too)
#   bash scripts/install-tools.sh --debian      only the Debian packages, without fmi-sim (what
#                                               bench/fresh_clone.py times on a bare Debian 12)
# Overrides, for those tests: LIBCLANG_SEARCH_ROOT and CROSS_ROOT (a folder standing for /),
# APT_GET (the apt-get command), AS_ROOT (1 or 0 instead of asking id -u).
set -euo pipefail
cd "$(dirname "$0")/.."
FMI_SIM_VERSION=0.7.0
APT_GET=${APT_GET:-apt-get}
AS_ROOT=${AS_ROOT:-$([ "$(id -u)" = 0 ] && echo 1 || echo 0)}

say() { echo "install-tools: $*"; }

# The Debian packages found missing, each once, installed together by install_missing.
MISSING=()
need() {  # need PACKAGE
  case " ${MISSING[*]:-} " in *" $1 "*) ;; *) MISSING+=("$1") ;; esac
}
install_missing() {  # install_missing WHAT-NEEDS-THEM: one apt-get call for every package needed
  [ ${#MISSING[@]} -gt 0 ] || return 0
  if [ "$AS_ROOT" = 1 ]; then
    say "installing Debian packages ${MISSING[*]} (for $1)"
    "$APT_GET" update -qq >/dev/null
    DEBIAN_FRONTEND=noninteractive "$APT_GET" install -y -qq "${MISSING[@]}" >/dev/null
  else
    echo "install-tools: $1 needs the Debian packages ${MISSING[*]}:" \
         "run 'sudo apt-get install ${MISSING[*]}', then this script again" >&2
    exit 1
  fi
  MISSING=()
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

check_libclang() { find_libclang >/dev/null || need libclang-dev; }
report_libclang() {
  local found
  if ! found=$(find_libclang); then
    echo "install-tools: libclang is still not where clang-sys looks after installing libclang-dev" \
         "(set LIBCLANG_PATH to the folder holding libclang.so)" >&2
    exit 1
  fi
  say "libclang for the fmi-sim build: $found"
}

# The cross tools, each checked by the exact file the build or the tests use, with the
# Debian package that installs it. All missing packages go in one apt-get call (what the
# install costs on a bare Debian 12: bench/fresh_clone.py).
CROSS_TOOLS=(
  "/usr/bin/x86_64-w64-mingw32-gcc gcc-mingw-w64-x86-64"        # the Windows DLLs
  "/usr/bin/x86_64-w64-mingw32-objdump binutils-mingw-w64-x86-64"  # their imports, checked
  "/usr/bin/aarch64-linux-gnu-gcc gcc-aarch64-linux-gnu"        # the aarch64 binaries
  "/usr/aarch64-linux-gnu/include/stdio.h libc6-dev-arm64-cross" # their C library
  "/usr/lib/wine/wine64 wine64"                                 # running the DLLs
  "/usr/lib/wine/wineserver64 wine64"
  "/usr/bin/qemu-aarch64 qemu-user"                             # running the aarch64 binaries
  "/usr/bin/cmake cmake"                                        # fmpy's build from the sources
)

check_cross() {
  local root=${CROSS_ROOT:-} entry file package
  for entry in "${CROSS_TOOLS[@]}"; do
    read -r file package <<<"$entry"
    [ -e "$root$file" ] || need "$package"
  done
}
report_cross() {
  local root=${CROSS_ROOT:-} entry file package
  for entry in "${CROSS_TOOLS[@]}"; do
    read -r file package <<<"$entry"
    if [ ! -e "$root$file" ]; then
      echo "install-tools: $file is still missing after installing $package" >&2
      exit 1
    fi
  done
  say "cross tools: MinGW-w64, aarch64 gcc, wine64, qemu-aarch64, cmake"
}

# The other Debian packages, each checked by the command or file its user runs, with the
# package that installs it.
OTHER_TOOLS=(
  "valgrind valgrind"                  # the FMU leak test
  "cc gcc"                             # building the FMUs
  "/usr/bin/chromium chromium"         # the report page test
)
have() { if [ "${1#/}" != "$1" ]; then [ -x "$1" ]; else command -v "$1" >/dev/null 2>&1; fi; }
check_others() {
  local entry tool package
  for entry in "${OTHER_TOOLS[@]}"; do
    read -r tool package <<<"$entry"
    have "$tool" || need "$package"
  done
}
report_others() {
  local entry tool package
  for entry in "${OTHER_TOOLS[@]}"; do
    read -r tool package <<<"$entry"
    have "$tool" || { echo "install-tools: $tool is still missing after installing $package" >&2; exit 1; }
  done
  say "valgrind: $(command -v valgrind), chromium: /usr/bin/chromium"
}

fmi_sim_version() { .tools/bin/fmi-sim --version 2>&1 || true; }
# fmi-sim 0.7.0 prints its version on stderr, as an error (exit code 1): read the text only,
# or pipefail fails the check whatever it printed
fmi_sim_built() { [ -x .tools/bin/fmi-sim ] && fmi_sim_version | grep -q "fmi-sim $FMI_SIM_VERSION"; }

case "${1:-}" in
  --libclang)
    check_libclang
    install_missing "the fmi-sim build (bindgen loads libclang)"
    report_libclang
    exit 0 ;;
  --cross)
    check_cross
    install_missing "the FMUs' Windows and ARM binaries"
    report_cross
    exit 0 ;;
  ""|--debian) ;;
  *) echo "install-tools: unknown option '$1' (options: --libclang, --cross, --debian, or none)" >&2; exit 2 ;;
esac

# Everything Debian gives, in one apt-get call: libclang too when fmi-sim is still to build
# (always with --debian, which stands for a machine that has built nothing yet).
check_others
check_cross
if [ "${1:-}" = "--debian" ] || ! fmi_sim_built; then
  check_libclang
  with_libclang=1
fi
install_missing "the tests and the FMU builds"
report_others
report_cross
[ -z "${with_libclang:-}" ] || report_libclang
[ "${1:-}" != "--debian" ] || exit 0

if fmi_sim_built; then
  say "fmi-sim $FMI_SIM_VERSION: .tools/bin/fmi-sim"
  exit 0
fi
command -v cargo >/dev/null 2>&1 || { echo "install-tools: building fmi-sim needs cargo (Rust, https://rustup.rs)" >&2; exit 1; }
say "building fmi-sim $FMI_SIM_VERSION from crates.io into .tools/ (a few minutes, once)"
cargo install --quiet --locked fmi-sim --version "$FMI_SIM_VERSION" --root .tools
fmi_sim_built || { echo "install-tools: .tools/bin/fmi-sim does not report version $FMI_SIM_VERSION" >&2; exit 1; }
say "fmi-sim $FMI_SIM_VERSION: .tools/bin/fmi-sim"
