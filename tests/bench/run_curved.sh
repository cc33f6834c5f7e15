#!/usr/bin/env bash
# The tables of docs/accuracy.md "Curved objects" and docs/gpu.md "Lights": Blender's cube, UV
# sphere and cylinder on a plane under a point light (tests/bench/curved_objects.py, the
# single-sided export), radbake's presets with gpu.light_shadows=rays (the default) and pixels
# (the test before 2026-12-25, bit for bit), against a long bake, against Blender Cycles, and the
# direct light alone against the reference backend's exact rays.
#   bash tests/bench/run_curved.sh [OUT_DIR]     (BUILD=build/release by default)
# Needs Debian's blender and python3-numpy; about 6 minutes on two cores, a third of it Cycles.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
BUILD=${BUILD:-$ROOT/build/release}
OUT=${1:-${TMPDIR:-/tmp}/radbake_curved}
SERVER=$BUILD/server/radbake-server
CONVERGE=$BUILD/tests/bench/radbake_converge
mkdir -p "$OUT"
cd "$OUT"

bake() {  # bake NAME SETTING...: one quiet bake into NAME/
  local name=$1
  shift
  local args=()
  for s in "$@"; do args+=(--set "$s"); done
  "$SERVER" bake single.glb --out "$name" --quiet "${args[@]}"
}
seconds() { python3 -c "import json, sys; print(round(json.load(open(sys.argv[1] + '/report.json'))['elapsed_ms'] / 1000, 2))" "$1"; }
cycles() {  # cycles OUT EXTRA...: 256 samples per pixel, 4 x 4 pixels per texel, seed 1
  local out=$1
  shift
  blender -b --factory-startup --python-exit-code 1 -P "$ROOT/tests/bench/cycles_bake.py" -- --scene ref/scene.glb --resolution 256 \
    --supersample 4 --samples 256 --seed 1 --out "$out" "$@" > "$out.log" 2>&1
}

blender -b --python "$ROOT/tests/bench/curved_objects.py" -- single.glb --single > export.log 2>&1
# The long bake: 1024-pixel maps, 2 x 2 patches, 1.5% asked (626 iterations).
bake ref quality.target_error=0.015 gpu.visibility_resolution=1024 solver.patch_size=2
for preset in draft preview production; do
  bake "$preset" quality=$preset
  bake "$preset-pixels" quality=$preset gpu.light_shadows=pixels
done
bake direct-exact solver.backend=reference effects.interreflection=off
for side in 256 512 1024; do
  for test in rays pixels; do
    bake "direct-$test-$side" quality=preview effects.interreflection=off gpu.light_shadows=$test gpu.visibility_resolution=$side \
      gpu.visibility_min_resolution=$side
  done
done
cycles cycles.exr
cycles cycles_direct.exr --direct-only

echo "== seconds per bake (report.json elapsed_ms)"
for name in ref draft draft-pixels preview preview-pixels production production-pixels; do echo "$name $(seconds "$name")"; done
echo "== against the long bake (ref)"
"$CONVERGE" single.glb --reference ref/irradiance.exr --compare {draft,preview,production}{,-pixels}/irradiance.exr | tail -6
echo "== against Cycles"
"$CONVERGE" single.glb --reference cycles.exr --compare ref/irradiance.exr {draft,preview,production}{,-pixels}/irradiance.exr | tail -7
echo "== direct light against the exact rays (solver.backend=reference)"
"$CONVERGE" single.glb --reference direct-exact/irradiance.exr --compare direct-{rays,pixels}-{256,512,1024}/irradiance.exr | tail -6
echo "== direct light against Cycles"
"$CONVERGE" single.glb --reference cycles_direct.exr --compare direct-exact/irradiance.exr direct-{rays,pixels}-256/irradiance.exr | tail -3
