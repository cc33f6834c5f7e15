#!/usr/bin/env bash
# The patch-size / batch / map-resolution study of docs/performance.md: the Cornell box at a
# 256 x 256 atlas to 1% residual on the vulkan backend against the reference (~10 minutes here).
#   bash tests/bench/run_patch_study.sh [build/release]
set -euo pipefail
cd "$(dirname "$0")/../.."
build=${1:-build/release}
cmake --preset release >/dev/null
cmake --build "$build" --target radbake_compare >/dev/null
"$build/tests/bench/radbake_compare" scenes/cornell_box.glb --set lightmap.resolution=256 --set solver.stop_residual=1e-2 \
  --variant solver.patch_size=1,gpu.batch=32,gpu.visibility_resolution=256 \
  --variant solver.patch_size=2,gpu.batch=32,gpu.visibility_resolution=256 \
  --variant solver.patch_size=4,gpu.batch=8,gpu.visibility_resolution=256 \
  --variant solver.patch_size=4,gpu.batch=32,gpu.visibility_resolution=256 \
  --variant solver.patch_size=4,gpu.batch=32,gpu.visibility_resolution=512 \
  --variant solver.patch_size=8,gpu.batch=32,gpu.visibility_resolution=256
