#!/usr/bin/env bash
# The README's main job: builds scanrig and runs it on simulated hardware.
# Today (foundation stage) that is the world simulator: it writes a station
# dataset with ground truth and shows what is in it. OUT=DIR picks the
# output folder (default: out/), SEED=N the world.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh default
out="${OUT:-out}"
seed="${SEED:-1}"
bin=build/default
station="$out/station-$seed"
rm -rf "$station"
"$bin/simulators/scanrig-sim" station --seed "$seed" -o "$station"
"$bin/tools/scanrig" info "$station/scan.ptx"
"$bin/tools/scanrig" info "$station/rig.toml"
"$bin/tools/scanrig" info "$station/truth/00.json"
echo
echo "Station written to $station:"
echo "  scan.ptx                the laser scan (PTX)"
echo "  preview/reflectance.png the laser's reflectance image"
echo "  photos/NN.png           the photos, one per pan position (NN.json: pan angle, time)"
echo "  truth/                  ground-truth cameras and the true colour of every scan cell"
echo "  rig.toml                the nominal rig, as a field engineer describes it"
echo "Look at $station/preview/reflectance.png next to $station/photos/00.png."
