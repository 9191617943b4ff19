#!/usr/bin/env bash
# Installs the Debian 12 packages scanrig needs to build and test, and any
# named as arguments (scripts/package.sh adds the packaging tools).
# Idempotent: silent when everything is already there. Runs apt-get as root
# (or via sudo).
set -euo pipefail

packages=(
  g++ cmake ninja-build pkg-config git
  libopencv-dev libeigen3-dev libspdlog-dev libserialport-dev libgpiod-dev
  linux-libc-dev libsystemd-dev libtomlplusplus-dev nlohmann-json3-dev libcli11-dev
  libgtest-dev libgmock-dev libbenchmark-dev libtinygltf-dev
  "$@"
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
[ ${#missing[@]} -eq 0 ] && exit 0

sudo=""
if [ "$(id -u)" != 0 ]; then
  command -v sudo >/dev/null || { echo "setup: need root or sudo to install: ${missing[*]}" >&2; exit 1; }
  sudo=sudo
fi
echo "setup: installing ${missing[*]}"
$sudo apt-get update -qq
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
