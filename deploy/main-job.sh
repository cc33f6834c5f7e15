#!/usr/bin/env bash
# The main job: installs what radbake needs, builds the release preset and bakes the Cornell box,
# writing its lightmaps, preview, report and lit scene into out/cornell_box/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/setup-debian.sh
cmake --preset release >/dev/null
cmake --build --preset release -j "$(nproc)" --target radbake-server
out=out/cornell_box
# 4 x 4 texel patches as shooters: ~2% from texel shooting at a fifteenth of the time (docs/performance.md).
./build/release/server/radbake-server bake scenes/cornell_box.glb --out "$out" --set solver.patch_size=4 "$@"
echo "lightmaps: $out/irradiance.exr $out/radiosity.exr"
echo "preview:   $out/preview.png"
echo "report:    $out/report.json   lit scene: $out/scene.glb"
