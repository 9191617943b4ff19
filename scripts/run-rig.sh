#!/usr/bin/env bash
# The README's main job: builds scanrig and runs it on simulated hardware.
# Until the daemon and the hardware simulators land, the simulated rig is
# the world simulator: it writes a station dataset (scan, photos at the
# planned pan positions, ground truth), and the offline pipeline
# (`scanrig process`) registers every photo and writes the texture map and
# the textured model. OUT=DIR picks the output folder (default: out/),
# SEED=N the world, SCENE=laboratory|farmhouse the scene.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh default
out="${OUT:-out}"
seed="${SEED:-1}"
scene="${SCENE:-laboratory}"
bin=build/default
station="$out/station-$seed"
result="$out/result-$seed"
rm -rf "$station" "$result"
"$bin/simulators/scanrig-sim" station --seed "$seed" --scene "$scene" -o "$station"
"$bin/tools/scanrig" process "$station" -o "$result"
echo
echo "Station (the simulated rig's data) in $station; results in $result:"
echo "  texture_borders.png  the colour texture map with each photo's area outlined (paper Fig. 8b)"
echo "  texture.png          the texture map in the laser grid"
echo "  coverage.png         how many photos cover each cell"
echo "  model.glb            the textured 3D model (open in a browser glTF viewer or Blender)"
echo "  model.obj/.ply       the same model for other tools"
echo "  registration/NN/     per photo: camera.yml, report.json, edge overlays (paper Figs. 3-5)"
echo "Compare $result/texture.png with the truth, $station/truth/texture.png."
