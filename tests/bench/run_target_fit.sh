#!/usr/bin/env bash
# The data quality.target_error's model is fitted to (server/engine/error_model.h): the Cornell
# box at the default 256 x 256 atlas as it converges, against the independent Cycles reference
# (tests/bench/reference/README.md), with target mode's own settings (the extrapolated tail, the
# chart-residual stop, 256-pixel maps shrinking to 128, m = 2) at patch sizes 2, 4 and 8, the
# emitting texels' patches (solver.emitter_patch_size) from 1 to the patch size.
# Writes docs/accuracy/target_fit.csv, then fits the model to it (tests/bench/fit_error_model.py, numpy).
# About 8 minutes on two cores.
#   bash tests/bench/run_target_fit.sh [build/release]
set -euo pipefail
cd "$(dirname "$0")/../.."
build=${1:-build/release}
cmake --build "$build" --target radbake_converge >/dev/null
reference=tests/bench/reference/cornell_256_cycles_irradiance.exr
csv=docs/accuracy/target_fit.csv
echo "label,iteration,seconds,residual,chart_residual,rms,rms_with_tail" > "$csv"
# Label pPeE: patch size P, emitting texels in patches of E (solver.emitter_patch_size).
for pe in "8 8" "8 4" "8 2" "8 1" "4 4" "4 2" "4 1" "2 2" "2 1"; do
  set -- $pe
  # quality.target_error only supplies the settings it implies; the patch sizes and a low stop
  # given here override its own, so each run follows one pair of patch sizes far down.
  "$build/tests/bench/radbake_converge" scenes/cornell_box.glb --reference "$reference" --csv "$csv" --label "p${1}e${2}" \
    --step 1.15 --set quality.target_error=0.05 --set solver.patch_size=$1 --set solver.emitter_patch_size=$2 \
    --set solver.stop_chart_residual=0.03 --set solver.max_seconds=${MAX_SECONDS:-60} >/dev/null
done
/usr/bin/python3 tests/bench/fit_error_model.py "$csv" --resolution 256
