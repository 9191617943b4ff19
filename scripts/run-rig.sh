#!/usr/bin/env bash
# The README's main job: builds scanrig and runs the whole rig on simulated
# hardware. `scanrig-sim rig` serves a simulated LMS-Z210 (TCP), camera and
# GPIO chip over one simulated world; `scanrigd` drives them through its
# real drivers; `scanrigctl` starts a scan with 12 photos and shows its
# progress. At the end: where the texture map, the Fig. 8b view and the
# model are, and each photo's registration quality.
# OUT=DIR picks the output folder (default: out/), SEED=N the world,
# SCENE=laboratory|farmhouse the scene, LINE_RATE=N the scanner's lines/s
# (the instrument's 20 by default: a frame takes about 95 s).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh default
out="$(mkdir -p "${OUT:-out}" && cd "${OUT:-out}" && pwd)"
seed="${SEED:-1}"
scene="${SCENE:-laboratory}"
rate="${LINE_RATE:-20}"
bin=build/default
rig="$out/rig-$seed"
rm -rf "$rig"
mkdir -p "$rig"
port=$(( 20000 + (RANDOM % 20000) ))
config="$rig/scanrig.toml"
cat > "$config" <<TOML
# The simulated rig: the daemon's configuration (docs/config.md), with its
# devices where scanrig-sim rig serves them.
[mount]
offset_m = [0.04, 0.0, 0.26]
[link]
transport = "tcp"
address = "127.0.0.1:$port"
[camera_device]
device = "sim:$rig/devices.sock"
trigger = "gpio"
trigger_delay_us = 2000  # the simulated camera's data sheet
[gpio]
chip = "sim:$rig/devices.sock"
trigger_line = "CAM_TRIGGER"
led_line = "STATUS_LED"
[storage]
path = "$rig/sessions"
[control]
socket = "$rig/control.sock"
group = ""
TOML

pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup EXIT
"$bin/simulators/scanrig-sim" rig --config "$config" --seed "$seed" --scene "$scene" \
  --line-rate "$rate" --truth "$rig/truth" > "$rig/rig.log" 2>&1 &
pids+=($!)
for _ in $(seq 600); do grep -q ready "$rig/rig.log" 2>/dev/null && break; sleep 0.1; done
grep ready "$rig/rig.log" || { cat "$rig/rig.log"; exit 1; }
"$bin/daemon/scanrigd" --config "$config" > "$rig/scanrigd.log" 2>&1 &
pids+=($!)
ctl() { "$bin/daemon/scanrigctl" --config "$config" "$@"; }
for _ in $(seq 100); do ctl status > /dev/null 2>&1 && break; sleep 0.1; done
ctl start --photos 12
ctl watch
echo
ctl status | sed -n '/^  [0-9][0-9] /p'
session=$(ctl --json status | sed -n 's/.*"session_dir":"\([^"]*\)".*/\1/p')
echo
echo "The session (a station dataset: scan.ptx, photos/, registration/NN/, result/) is $session"
echo "  result/texture_borders.png  the texture map with each photo's area outlined (paper Fig. 8b)"
echo "  result/texture.png          the texture map in the laser grid"
echo "  result/model.glb            the textured 3D model (a browser glTF viewer or Blender)"
echo "  registration/NN/            per photo: camera.yml, report.json, edge overlays (Figs. 3-5)"
echo "Ground truth: $rig/truth (texture.png; frame-SEQ.json, the true camera of each frame)."
echo "Logs: $rig/rig.log, $rig/scanrigd.log"
