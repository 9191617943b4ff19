#!/usr/bin/env bash
# Builds the Debian packages (scanrig, scanrig-sim) from this tree with
# debhelper, and checks them with lintian. Usage: package.sh [OUTDIR]
# (default out/pkg). The packages land in OUTDIR; the build runs in a copy
# of the tree there, so the work tree is never touched.
set -euo pipefail
cd "$(dirname "$0")/.."
out="$(realpath -m "${1:-out/pkg}")"
# OUTDIR is emptied first: only when it is new, empty or an earlier output.
if [ -d "$out" ] && [ -n "$(ls -A "$out")" ] && [ ! -f "$out/build.log" ]; then
  echo "package: $out is not empty and holds no earlier package build; give another OUTDIR" >&2
  exit 2
fi
bash scripts/setup.sh debhelper dpkg-dev fakeroot help2man lintian
rm -rf "$out"
mkdir -p "$out/src"
: >"$out/build.log"  # marks OUTDIR as this script's
# The tracked files only: no build trees or outputs in the package's source.
git ls-files -z | xargs -0 cp --parents -t "$out/src"
(cd "$out/src" && dpkg-buildpackage -b -us -uc --jobs=auto >"$out/build.log" 2>&1) || {
  tail -40 "$out/build.log" >&2
  echo "package: dpkg-buildpackage failed; log in $out/build.log" >&2
  exit 1
}
rm -rf "$out/src"
ls "$out"/*.deb
# Errors fail the build; warnings are shown.
lintian --fail-on error --tag-display-limit 0 "$out"/*.changes | tee "$out/lintian.txt"
echo "package: $(ls "$out"/*.deb | wc -l) packages in $out (lintian: $out/lintian.txt)"
