#!/usr/bin/env bash
# The Cornell box at a 128 x 128 atlas as it converges, against the stored converged reference
# (tests/bench/reference/README.md): true RMS error, residual and chart residual against time for
# patch sizes 2, 4 and 8, with and without the extrapolated tail; then the finished bakes of
# quality.target_error 0.05 and 0.02, and the same with the previous model's settings (no tail,
# the residual stop). Writes docs/accuracy/converge.csv (~6 minutes on two cores).
#   bash tests/bench/run_converge.sh [build/release]
set -euo pipefail
cd "$(dirname "$0")/../.."
build=${1:-build/release}
cmake --build "$build" --target radbake_converge >/dev/null
reference=tests/bench/reference/cornell_128_irradiance.exr
csv=docs/accuracy/converge.csv
echo "label,iteration,seconds,residual,chart_residual,rms,rms_with_tail" > "$csv"
run() { "$build/tests/bench/radbake_converge" scenes/cornell_box.glb --reference "$reference" --csv "$csv" --set lightmap.resolution=128 "$@"; }
for p in 2 4 8; do
  run --label "p$p" --step 1.4 --set solver.patch_size=$p --set solver.stop_residual=0.003
done
# The previous model: residual stop at (what the floor leaves) / 1.2, no tail.
run --label "target0.05" --step 100 --set quality.target_error=0.05
run --label "target0.05_previous" --step 100 --set quality.target_error=0.05 --set solver.extrapolate=off --set solver.stop_residual=0.0345
run --label "target0.02" --step 100 --set quality.target_error=0.02
run --label "target0.02_previous" --step 100 --set quality.target_error=0.02 --set solver.extrapolate=off --set solver.stop_residual=0.0118
