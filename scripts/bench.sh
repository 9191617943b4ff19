#!/usr/bin/env bash
# Runs a benchmark and prints its table. Usage: bench.sh foundation [ARGS...]
set -euo pipefail
cd "$(dirname "$0")/.."
name="${1:-foundation}"
shift || true
bash scripts/build.sh default
mkdir -p out
"build/default/bench/${name}_bench" --json "out/bench-${name}.json" "$@"
echo "JSON: out/bench-${name}.json"
