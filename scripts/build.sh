#!/usr/bin/env bash
# Configures and builds one preset (default, debug or asan). Usage: build.sh [PRESET]
set -euo pipefail
cd "$(dirname "$0")/.."
preset="${1:-default}"
bash scripts/setup.sh
if [ ! -f "build/$preset/build.ninja" ]; then
  cmake --preset "$preset" >/dev/null
fi
log="build/$preset/build.log"
echo "building ($preset)..."
if ! cmake --build --preset "$preset" -- -j"$(nproc)" >"$log" 2>&1; then
  cat "$log"
  echo "build failed (log: $log)" >&2
  exit 1
fi
