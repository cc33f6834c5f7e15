#!/usr/bin/env bash
# radbake against a peer baker, Blender Cycles (Debian's blender), on the same machine and atlas:
# time and true error of each, against one converged reference (tests/bench/reference/README.md).
#   bash tests/bench/run_peer.sh [build/release]
#   REPS=3 SAMPLES="16 64 256 1024" LONG_SAMPLES="4096" TARGETS="0.1 0.05 0.02" PRESETS="draft preview production" bash tests/bench/run_peer.sh
# Every configuration runs REPS times (LONG_SAMPLES once), the two bakers' runs interleaved so
# that both see the same machine; times are the median of the whole process (set-up, bake and
# writing the lightmap: radbake-server bake against blender -b with its start-up and import).
# Cycles bakes with as many threads as radbake has CPU cores for lavapipe (THREADS, default
# nproc), and as the reference was made: SUPERSAMPLE x SUPERSAMPLE pixels per texel (default 4),
# each texel the mean of its pixels on a triangle, so that "N spp" is N samples per texel
# (N / SUPERSAMPLE^2 per pixel). At one pixel per texel Cycles fills a chart's edge texels from
# the nearest baked pixel, in radbake's tight atlas often another chart's: 2.5% from the
# reference at 1024 samples, where its noise alone is about 1%. Writes docs/performance/peer_cornell.csv and, with python3-matplotlib, the plot
# docs/performance/peer_cornell.png; also radbake's own curve as it converges
# (docs/performance/peer_cornell_curve.csv). ~30 minutes on two cores.
set -euo pipefail
shopt -s inherit_errexit
cd "$(dirname "$0")/../.."
build=${1:-build/release}
REPS=${REPS:-3}
SAMPLES=${SAMPLES:-16 64 256 1024}
LONG_SAMPLES=${LONG_SAMPLES:-4096}
TARGETS=${TARGETS:-0.1 0.05 0.02}
PRESETS=${PRESETS:-draft preview production}
THREADS=${THREADS:-$(nproc)}
SUPERSAMPLE=${SUPERSAMPLE:-4}
command -v blender >/dev/null || { echo "run_peer.sh: needs blender (apt-get install blender python3-numpy)" >&2; exit 1; }
# cycles_bake.py reads the baked image with numpy, which Debian's blender neither depends on nor recommends.
python3 -c "import numpy" 2>/dev/null || { echo "run_peer.sh: needs numpy for Blender's Python (apt-get install python3-numpy)" >&2; exit 1; }
cmake --build "$build" --target radbake-server radbake_converge >/dev/null
server=$build/server/radbake-server
converge=$build/tests/bench/radbake_converge
scene=scenes/cornell_box.glb
reference=tests/bench/reference/cornell_256_cycles_irradiance.exr
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p docs/performance
csv=docs/performance/peer_cornell.csv
curve=docs/performance/peer_cornell_curve.csv

blender -b --factory-startup --python-exit-code 1 -P tests/bench/cycles_bake.py -- --self-check 2>&1 | grep '^self-check'
# The atlas both bakers fill: radbake's scene.glb carries it as TEXCOORD_1 (any bake writes it).
"$server" bake "$scene" --out "$work/atlas" --quiet --set solver.max_iterations=1 >/dev/null
atlas_glb=$work/atlas/scene.glb

seconds() { local t0 t1; t0=$(date +%s.%N); "$@" >/dev/null 2>&1; t1=$(date +%s.%N); awk "BEGIN { printf \"%.2f\", $t1 - $t0 }"; }
# The last line is the figure ("FILE rms X"); one before it may say which texels the reference leaves out.
rms() { "$converge" "$scene" --reference "$reference" --compare "$1" | tail -n 1 | awk '{print $3}'; }
echo "baker,config,run,seconds,rms" > "$csv"
run_cycles() {  # samples run
  local out=$work/cycles_$1_$2.exr s
  s=$(seconds blender -b --factory-startup --python-exit-code 1 -P tests/bench/cycles_bake.py -- --scene "$atlas_glb" \
      --resolution 256 --samples "$(($1 / (SUPERSAMPLE * SUPERSAMPLE)))" --supersample "$SUPERSAMPLE" --seed "$2" --threads "$THREADS" --out "$out")
  echo "cycles,$1 spp,$2,$s,$(rms "$out")" | tee -a "$csv"
}
run_radbake() {  # label run settings...
  local label=$1 run=$2 s; shift 2
  rm -rf "$work/rb"
  s=$(seconds "$server" bake "$scene" --out "$work/rb" --quiet "$@")
  echo "radbake,$label,$run,$s,$(rms "$work/rb/irradiance.exr")" | tee -a "$csv"
}
for run in $(seq 1 "$REPS"); do
  for spp in $SAMPLES; do run_cycles "$spp" "$((100 + run))"; done
  for t in $TARGETS; do run_radbake "target_error=$t" "$run" --set quality.target_error="$t"; done
  for p in $PRESETS; do run_radbake "quality=$p" "$run" --set quality="$p"; done
done
for spp in $LONG_SAMPLES; do run_cycles "$spp" 101; done

# radbake's error as it goes (the target 2% settings, run past their stop), against the same reference.
echo "label,iteration,seconds,residual,chart_residual,rms,rms_with_tail" > "$curve"
"$converge" "$scene" --reference "$reference" --csv "$curve" --label target0.02 --step 1.3 --set quality.target_error=0.02 >/dev/null

# Medians per configuration (the table docs/performance.md quotes) and, with python3-matplotlib,
# the plot.
/usr/bin/python3 tests/bench/plot_peer.py "$csv" "$curve" docs/performance/peer_cornell.png
