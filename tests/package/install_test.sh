#!/usr/bin/env bash
# The packages in a fresh minimal Debian 12 root (issue 7, docs/deploy.md):
#  1. `apt-get install ./scanrig_*.deb ./scanrig-sim_*.deb` resolves every
#     dependency from Debian;
#  2. the files land where docs/deploy.md says, the user and group exist,
#     the configuration is a conffile, every program answers --help and
#     --version;
#  3. `systemd-analyze verify` of the installed unit prints nothing;
#  4. the installed scanrigd runs a short scan against the installed
#     simulators, into /var/lib/scanrig;
#  5. upgrade: with the configuration edited and that session recorded,
#     version N+1 installs over N and both are still there;
#  6. purge removes /etc/scanrig and never the sessions.
# N+1 is N's package with its version raised (dpkg-deb -R / -b): what an
# upgrade exercises is dpkg's and the maintainer scripts' handling, which
# does not depend on the binaries inside.
# Usage: install_test.sh PKGDIR WORKDIR   (root: debootstrap and chroot)
set -euo pipefail
pkg="$(realpath "$1")"
work="$(realpath -m "$2")"
root="$work/root"
say() { echo "install-test: $*"; }
fail() {
  echo "install-test: FAILED: $*" >&2
  exit 1
}
[ "$(id -u)" = 0 ] || fail "needs root (debootstrap, chroot)"
deb=$(ls "$pkg"/scanrig_*.deb | grep -v dbgsym | head -1)
sim=$(ls "$pkg"/scanrig-sim_*.deb | grep -v dbgsym | head -1)
[ -f "$deb" ] && [ -f "$sim" ] || fail "no scanrig and scanrig-sim packages in $pkg"
version=$(dpkg-deb -f "$deb" Version)

pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  for m in proc dev/pts; do mountpoint -q "$root/$m" && umount -l "$root/$m" || true; done
}
trap cleanup EXIT
in_root() {
  chroot "$root" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin HOME=/root \
    DEBIAN_FRONTEND=noninteractive LC_ALL=C.UTF-8 "$@"
}
# For background jobs: the job's PID is then the program's (chroot and env exec).
in_root_exec() {
  exec chroot "$root" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin HOME=/root \
    LC_ALL=C.UTF-8 "$@"
}

say "a fresh minimal Debian 12 in $root"
# WORKDIR is this test's own: emptied only when new, empty or an earlier run's.
if [ -d "$work" ] && [ -n "$(ls -A "$work")" ] && [ ! -f "$work/.scanrig-install-test" ]; then
  fail "$work is not empty and holds no earlier run of this test; give another WORKDIR"
fi
rm -rf "$root"
mkdir -p "$work"
touch "$work/.scanrig-install-test"
if [ -n "${INSTALL_TEST_ROOT_FROM:-}" ]; then
  cp -a "$INSTALL_TEST_ROOT_FROM" "$root"  # a pristine debootstrap made earlier (development)
else
  mkdir -p "$work/cache"
  bash scripts/setup.sh debootstrap
  debootstrap --variant=minbase --cache-dir="$work/cache" bookworm "$root" \
    http://deb.debian.org/debian >"$work/debootstrap.log" 2>&1 ||
    { tail -20 "$work/debootstrap.log"; fail "debootstrap"; }
fi
mount -t proc proc "$root/proc"
printf '#!/bin/sh\nexit 101\n' >"$root/usr/sbin/policy-rc.d"  # no services started in the root
chmod +x "$root/usr/sbin/policy-rc.d"

say "1. apt-get install of $(basename "$deb") and $(basename "$sim")"
cp "$deb" "$sim" "$root/tmp/"
in_root apt-get update -qq
# A head boots systemd: the root gets it first (minbase has no init).
in_root apt-get install -y -qq --no-install-recommends systemd >"$work/apt.log" 2>&1 ||
  { tail -30 "$work/apt.log"; fail "apt-get install systemd"; }
in_root apt-get install -y -qq --no-install-recommends "/tmp/$(basename "$deb")" \
  "/tmp/$(basename "$sim")" >>"$work/apt.log" 2>&1 || { tail -30 "$work/apt.log"; fail "apt-get install"; }

say "2. files, user, conffile, --help and --version"
for f in /usr/bin/scanrigd /usr/bin/scanrigctl /usr/bin/scanrig /usr/bin/scanrig-sim \
  /etc/scanrig/scanrig.toml /lib/systemd/system/scanrig.service \
  /lib/udev/rules.d/60-scanrig-gpio.rules /usr/share/doc/scanrig/copyright /usr/share/man/man1/scanrigd.1.gz \
  /usr/share/man/man1/scanrigctl.1.gz /usr/share/man/man1/scanrig.1.gz \
  /usr/share/man/man1/scanrig-sim.1.gz; do
  [ -e "$root$f" ] || fail "$f is not installed"
done
ls "$root"/usr/share/doc/scanrig/deploy.md* >/dev/null 2>&1 || fail "docs/deploy.md is not installed"
in_root getent passwd scanrig >/dev/null || fail "no user scanrig"
in_root getent group gpio >/dev/null || fail "no group gpio"
in_root dpkg-query -W -f='${Conffiles}\n' scanrig | grep -q /etc/scanrig/scanrig.toml ||
  fail "/etc/scanrig/scanrig.toml is not a conffile"
for p in scanrigd scanrigctl scanrig scanrig-sim; do
  in_root "$p" --help >/dev/null || fail "$p --help"
  in_root "$p" --version | grep -q "$p ${version%%-*}" || fail "$p --version is not $version"
done
[ -L "$root/etc/systemd/system/multi-user.target.wants/scanrig.service" ] ||
  fail "scanrig.service is not enabled"

say "3. systemd-analyze verify of the installed unit"
out=$(in_root systemd-analyze verify /lib/systemd/system/scanrig.service 2>&1 || true)
[ -z "$out" ] || fail "systemd-analyze verify printed: $out"

say "4. a short scan with the installed scanrigd against the installed simulators"
rig=/tmp/rig
mkdir -p "$root$rig"
port=$((20000 + RANDOM % 20000))
cat >"$root$rig/scanrig.toml" <<TOML
[scanner]
rows = 111
columns = 231
azimuth_span_deg = 166.5
[camera]
width = 384
height = 256
focal_px = 350
[mount]
offset_m = [0.04, 0.0, 0.26]
[link]
transport = "tcp"
address = "127.0.0.1:$port"
[camera_device]
device = "sim:$rig/devices.sock"
trigger = "gpio"
timeout_ms = 10000
[gpio]
chip = "sim:$rig/devices.sock"
trigger_line = "CAM_TRIGGER"
led_line = "STATUS_LED"
[storage]
path = "/var/lib/scanrig"
[control]
socket = "$rig/control.sock"
group = ""
threads = 1
TOML
in_root_exec scanrig-sim rig --config "$rig/scanrig.toml" --seed 3 --line-rate 200 --threads 1 \
  >"$root$rig/rig.log" 2>&1 &
pids+=($!)
for _ in $(seq 600); do grep -q ready "$root$rig/rig.log" && break; sleep 0.1; done
grep -q ready "$root$rig/rig.log" || { cat "$root$rig/rig.log"; fail "scanrig-sim rig did not come up"; }
in_root_exec scanrigd --config "$rig/scanrig.toml" >"$root$rig/scanrigd.log" 2>&1 &
pids+=($!)
ctl() { in_root scanrigctl --config "$rig/scanrig.toml" "$@"; }
for _ in $(seq 300); do ctl status >/dev/null 2>&1 && break; sleep 0.1; done
ctl start --photos 2 >/dev/null || { cat "$root$rig/scanrigd.log"; fail "scanrigctl start"; }
done_scan=""
for _ in $(seq 600); do
  s=$(ctl --json status 2>/dev/null || true)
  if echo "$s" | grep -q '"state":"idle"' && echo "$s" | grep -q '"result"'; then
    done_scan=yes
    break
  fi
  sleep 0.5
done
[ -n "$done_scan" ] || { cat "$root$rig/scanrigd.log"; fail "the scan did not end"; }
session=$(ls -d "$root"/var/lib/scanrig/*/ | head -1)
[ -f "$session/scan.ptx" ] || fail "the session $session has no scan.ptx"
[ -f "$session/result/texture.png" ] || fail "the session $session has no result/texture.png"
for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
wait 2>/dev/null || true
pids=()
say "   session $(basename "$session"): $(ls "$session" | tr '\n' ' ')"

say "5. upgrade to N+1 with an edited configuration and a recorded session"
sed -i 's/^address = .*/address = "10.1.2.3:20002"  # edited on this head/' "$root/etc/scanrig/scanrig.toml"
next="$work/next"
rm -rf "$next"
mkdir -p "$next"
dpkg-deb -R "$deb" "$next/tree"
sed -i "s/^Version: .*/Version: ${version}+1/" "$next/tree/DEBIAN/control"
dpkg-deb -b "$next/tree" "$next/scanrig_${version}+1.deb" >/dev/null
cp "$next/scanrig_${version}+1.deb" "$root/tmp/"
in_root apt-get install -y -qq --no-install-recommends "/tmp/scanrig_${version}+1.deb" \
  >>"$work/apt.log" 2>&1 || { tail -30 "$work/apt.log"; fail "apt-get install of N+1"; }
[ "$(in_root dpkg-query -W -f='${Version}' scanrig)" = "${version}+1" ] || fail "N+1 is not installed"
grep -q "edited on this head" "$root/etc/scanrig/scanrig.toml" || fail "the upgrade lost the edited configuration"
[ -f "$session/result/texture.png" ] || fail "the upgrade lost the session"

say "6. purge removes the configuration, keeps the sessions"
in_root apt-get purge -y -qq scanrig >>"$work/apt.log" 2>&1 || fail "apt-get purge"
[ ! -e "$root/etc/scanrig" ] || fail "/etc/scanrig is still there after purge"
[ -f "$session/result/texture.png" ] || fail "purge removed the session"
say "passed ($deb)"
