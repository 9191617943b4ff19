#!/usr/bin/env bash
# scanrig for an arm64 head, on this (amd64) machine, in one command:
#   1. a sysroot of Debian 12's arm64 packages (the build dependencies),
#      made once in build/arm64-sysroot by mmdebstrap (extract only: nothing
#      of arm64 runs to make it), with a dpkg database for dpkg-shlibdeps;
#   2. a cross build with Debian's aarch64-linux-gnu compiler
#      (cmake/aarch64-linux-gnu.cmake) in build/arm64;
#   3. the unit and driver tests (ctest -L 'unit|drivers') run under
#      qemu-aarch64-static -L SYSROOT. The functional tests start other
#      programs, which qemu's user mode cannot do without binfmt_misc, so
#      they run on amd64 only;
#   4. the arm64 packages, built by dpkg-buildpackage -a arm64 against the
#      sysroot, with computed dependencies, checked by lintian, in OUTDIR.
# Usage: arm64.sh [OUTDIR] (default out/pkg-arm64). ARM64_TESTS=0 skips 3.
# Needs root or sudo for apt-get and mmdebstrap; about 1.5 GiB of disk.
set -euo pipefail
cd "$(dirname "$0")/.."
root="$(pwd)"
out="$(realpath -m "${1:-out/pkg-arm64}")"
sysroot="$root/build/arm64-sysroot"
if [ -d "$out" ] && [ -n "$(ls -A "$out")" ] && [ ! -f "$out/build.log" ]; then
  echo "arm64: $out is not empty and holds no earlier package build; give another OUTDIR" >&2
  exit 2
fi
sudo=""
[ "$(id -u)" = 0 ] || sudo=sudo

bash scripts/setup.sh crossbuild-essential-arm64 qemu-user-static mmdebstrap \
  debhelper dpkg-dev fakeroot help2man lintian

# The target's build dependencies: the libraries of debian/control and
# the test frameworks (scripts/setup.sh installs the same for amd64).
packages=(
  libc6-dev libstdc++-12-dev
  libopencv-dev libeigen3-dev libspdlog-dev libserialport-dev libgpiod-dev linux-libc-dev
  libsystemd-dev libtomlplusplus-dev nlohmann-json3-dev libcli11-dev libtinygltf-dev
  libgtest-dev libgmock-dev libbenchmark-dev
)
wanted="${packages[*]}"
if [ ! -f "$sysroot/.scanrig-packages" ] || [ "$(cat "$sysroot/.scanrig-packages")" != "$wanted" ]; then
  echo "arm64: making the sysroot in $sysroot (downloads about 450 packages)"
  $sudo rm -rf "$sysroot"
  mkdir -p "$(dirname "$sysroot")"
  # Debian's own mirror, as the host's apt uses for bookworm.
  $sudo mmdebstrap --quiet --variant=extract --architectures=arm64 --skip=cleanup/apt/cache \
    --include="$(IFS=,; echo "${packages[*]}")" bookworm "$sysroot" \
    http://deb.debian.org/debian >"$root/build/arm64-sysroot.log" 2>&1 || {
    tail -20 "$root/build/arm64-sysroot.log" >&2
    echo "arm64: mmdebstrap failed; log in build/arm64-sysroot.log" >&2
    exit 1
  }
  # qemu -L looks up every path in the sysroot first: its /dev (device
  # nodes without a devpts behind them) would stand in for the host's.
  $sudo rm -rf "$sysroot/dev"
  # Links such as usr/lib/aarch64-linux-gnu/libz.so -> /lib/... would
  # point into the host: make them relative, inside the sysroot.
  while IFS= read -r -d '' link; do
    target="$(readlink "$link")"
    $sudo ln -sfn "$(realpath -m --relative-to="$(dirname "$link")" "$sysroot$target")" "$link"
  done < <(find "$sysroot" -type l -lname '/*' -print0)
  # The reference BLAS and LAPACK are found through alternatives that their
  # maintainer scripts would have made (OpenCV links them).
  lib="$sysroot/usr/lib/aarch64-linux-gnu"
  for alt in blas/libblas.so.3 lapack/liblapack.so.3 blas/libblas.so lapack/liblapack.so; do
    if [ -e "$lib/$alt" ] && [ ! -e "$lib/$(basename "$alt")" ]; then
      $sudo ln -s "$alt" "$lib/$(basename "$alt")"
    fi
  done
  # A dpkg database of what was extracted, so that dpkg-shlibdeps can tell
  # which package holds each library and read its symbols and shlibs.
  # The file lists carry the sysroot's path, where the libraries are.
  db="$sysroot/var/lib/dpkg"
  tmp="$(mktemp -d)"
  $sudo mkdir -p "$db/info"
  status="$tmp/status"
  : >"$status"
  for deb in "$sysroot"/var/cache/apt/archives/*.deb; do
    pkg="$(dpkg-deb -f "$deb" Package)"
    name="$pkg"
    [ "$(dpkg-deb -f "$deb" Multi-Arch)" = same ] && name="$pkg:$(dpkg-deb -f "$deb" Architecture)"
    { dpkg-deb -f "$deb"; echo "Status: install ok installed"; echo; } >>"$status"
    dpkg-deb --fsys-tarfile "$deb" | tar -t | sed -n "s|^\./\(.\+[^/]\)/\?$|$sysroot/\1|p" \
      >"$tmp/$name.list"
    rm -rf "$tmp/ctrl"
    dpkg-deb -e "$deb" "$tmp/ctrl"
    for f in shlibs symbols; do
      [ -f "$tmp/ctrl/$f" ] && cp "$tmp/ctrl/$f" "$tmp/$name.$f"
    done
  done
  # Format 1: file names carry the architecture of Multi-Arch: same packages.
  echo 1 | $sudo tee "$db/info/format" >/dev/null
  $sudo cp "$status" "$db/status"
  $sudo cp "$tmp"/*.list "$db/info/"
  $sudo cp "$tmp"/*.shlibs "$tmp"/*.symbols "$db/info/" 2>/dev/null || true
  rm -rf "$tmp"
  echo "$wanted" | $sudo tee "$sysroot/.scanrig-packages" >/dev/null
fi

echo "arm64: building in build/arm64"
if [ ! -f build/arm64/build.ninja ]; then
  cmake -S . -B build/arm64 -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DCMAKE_TOOLCHAIN_FILE="$root/cmake/aarch64-linux-gnu.cmake" \
    -DSCANRIG_SYSROOT="$sysroot" >/dev/null
fi
cmake --build build/arm64 -j"$(nproc)" >build/arm64/build.log 2>&1 || {
  tail -40 build/arm64/build.log >&2
  echo "arm64: build failed (log: build/arm64/build.log)" >&2
  exit 1
}
file build/arm64/tools/scanrig | sed 's/^/arm64: /'

# Left out under emulation, for what qemu is, not for what scanrig does:
# - two serial tests over a pty: qemu 7.2's user mode does not implement
#   the TCGETS2/TCSETS2 ioctls, which the driver uses to set the baud rate
#   again on the pty a pulled cable brings back ("cannot set baud rate:
#   Function not implemented"), and the simulator to read the host's rate;
# - two V4L2 simulator tests that bound how soon a frame comes (200 ms)
#   and how many damaged ones a second brings, which an emulator about 25
#   times slower than the head does not meet.
emulation_limits='^LmsZ210Pty\.(EveryLineOnceInOrderThroughNoiseAndTwoPulledCables|WrongBaudRateIsAClearErrorNotAHang)$'
emulation_limits+='|^V4l2Sim\.(CaptureGivesAFrameExposedAfterTheRequest|SurvivesDamagedFramesLostSignalAndAQuietDevice)$'
if [ "${ARM64_TESTS:-1}" = 1 ]; then
  echo "arm64: unit and driver tests under qemu-aarch64-static (about 25 minutes)"
  ctest --test-dir build/arm64 -L 'unit|drivers' -E "$emulation_limits" --output-on-failure \
    -j"$(nproc)" --timeout 1200
fi

echo "arm64: packages in $out"
rm -rf "$out"
mkdir -p "$out/src"
: >"$out/build.log"
git ls-files -z | xargs -0 cp --parents -t "$out/src"
# -d: the build dependencies are the sysroot's, not this machine's dpkg's.
(cd "$out/src" && SCANRIG_SYSROOT="$sysroot" DEB_BUILD_OPTIONS=nocheck \
  dpkg-buildpackage -a arm64 -d -b -us -uc --jobs=auto >"$out/build.log" 2>&1) || {
  tail -40 "$out/build.log" >&2
  echo "arm64: dpkg-buildpackage failed; log in $out/build.log" >&2
  exit 1
}
rm -rf "$out/src"
for deb in "$out"/*.deb; do
  echo "arm64: $(basename "$deb"): $(dpkg-deb -f "$deb" Architecture); Depends: $(dpkg-deb -f "$deb" Depends)"
done
lintian --fail-on error --tag-display-limit 0 "$out"/*.changes | tee "$out/lintian.txt"
echo "arm64: $(ls "$out"/*.deb | wc -l) packages in $out (lintian: $out/lintian.txt)"
