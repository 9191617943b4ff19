#!/usr/bin/env bash
# The README's test command: installs what is missing, builds, runs every test.
# TEST_SANITIZE=1 builds and runs under AddressSanitizer + UBSan instead.
# Extra arguments go to ctest (for example: -L unit, -R Ptx); without them
# the package tests run too (below).
set -euo pipefail
cd "$(dirname "$0")/.."
preset=default
[ "${TEST_SANITIZE:-0}" = 1 ] && preset=asan
bash scripts/build.sh "$preset"
export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"
ctest --test-dir "build/$preset" --output-on-failure -j"$(nproc)" "$@"

# The whole suite (no ctest arguments), plain build: the Debian packages are
# built and lintian-checked, then installed, used, upgraded and purged in a
# fresh debootstrap root (tests/package/install_test.sh; needs root).
# TEST_PACKAGE=0 leaves them out.
if [ "$preset" = default ] && [ $# -eq 0 ] && [ "${TEST_PACKAGE:-1}" = 1 ]; then
  if [ "$(id -u)" = 0 ]; then
    bash scripts/package.sh out/pkg
    bash tests/package/install_test.sh out/pkg out/install-test
  elif command -v sudo >/dev/null; then
    bash scripts/package.sh out/pkg
    sudo bash tests/package/install_test.sh out/pkg out/install-test
  else
    echo "run-tests: package install test skipped: it needs root or sudo (debootstrap, chroot)" >&2
  fi
fi
