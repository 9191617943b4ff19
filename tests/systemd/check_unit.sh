#!/usr/bin/env bash
# Checks systemd/scanrig.service the way systemd would read it:
# `systemd-analyze verify` must print nothing (it exits 0 even on unknown
# keys and bad values), and `systemd-analyze security --offline=true` must
# rate it at most 2.0 (--threshold is on a 0-100 scale). The daemon binary
# is not installed here, so ExecStart points at an executable that exists.
# Usage: check_unit.sh UNIT EXECUTABLE. Exit 77 (skipped) without systemd-analyze.
set -euo pipefail
unit="$1"
exe="$2"
command -v systemd-analyze >/dev/null || { echo "no systemd-analyze"; exit 77; }
dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT
sed "s|^ExecStart=/usr/bin/scanrigd|ExecStart=$exe|" "$unit" > "$dir/scanrig.service"
grep -q "^ExecStart=$exe" "$dir/scanrig.service" || { echo "no ExecStart=/usr/bin/scanrigd in $unit"; exit 1; }
out="$(cd "$dir" && systemd-analyze verify ./scanrig.service 2>&1 || true)"
if [ -n "$out" ]; then
  echo "systemd-analyze verify complains:"
  echo "$out"
  exit 1
fi
(cd "$dir" && systemd-analyze security --offline=true --threshold=20 ./scanrig.service) | tail -1
