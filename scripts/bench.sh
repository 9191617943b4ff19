#!/usr/bin/env bash
# Runs a benchmark and prints its table. Usage: bench.sh foundation [ARGS...]
set -euo pipefail
cd "$(dirname "$0")/.."
name="${1:-foundation}"
shift || true
bash scripts/build.sh default
mkdir -p out
# The drivers bench runs the serial driver on a pty: libserialport needs the
# test shim for that (tests/drivers/pty_shim.cpp).
preload=""
[ "$name" = drivers ] && [ -f build/default/tests/libpty_shim.so ] && preload=build/default/tests/libpty_shim.so
LD_PRELOAD="$preload" "build/default/bench/${name}_bench" --json "out/bench-${name}.json" "$@"
echo "JSON: out/bench-${name}.json"
