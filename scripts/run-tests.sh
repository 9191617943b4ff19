#!/usr/bin/env bash
# The README's test command: installs what is missing, builds, runs every test.
# TEST_SANITIZE=1 builds and runs under AddressSanitizer + UBSan instead.
# Extra arguments go to ctest (for example: -L unit, -R Ptx).
set -euo pipefail
cd "$(dirname "$0")/.."
preset=default
[ "${TEST_SANITIZE:-0}" = 1 ] && preset=asan
bash scripts/build.sh "$preset"
export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"
ctest --test-dir "build/$preset" --output-on-failure -j"$(nproc)" "$@"
