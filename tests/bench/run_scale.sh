#!/usr/bin/env bash
# How a shot's cost grows with the scene (issue 14 item 6): per shot against triangles (the
# Cornell box's 32, then the atrium of tests/bench/atrium.cpp from ~10k to ~930k triangles by its
# --detail, all at a 512 x 512 atlas) and against texels (the Cornell box from 320^2 to 2560^2,
# ~67k to ~4.4M texels). Each point is one radbake_perf process (texel shooters, K = 32, the
# steady state after the lights), so its peak RSS is its own. Writes docs/performance/scale.csv
# and prints it as a table. About 6 minutes on two cores.
#   bash tests/bench/run_scale.sh [build/release]
#   DETAILS="0.1 0.3 1 1.6 2.7" RESOLUTIONS="320 640 1280 2560" bash tests/bench/run_scale.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
build=${1:-build/release}
DETAILS=${DETAILS:-0.1 0.3 1 1.6 2.7}
RESOLUTIONS=${RESOLUTIONS:-320 640 1280 2560}
cmake --build "$build" --target radbake_perf radbake_atrium >/dev/null
perf=$build/tests/bench/radbake_perf
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
csv=docs/performance/scale.csv
mkdir -p docs/performance
echo "curve,scene,triangles,atlas,texels,ms_per_shot,visibility_ms_per_map,receivers_ns_per_texel_shot,peak_rss_mib" > "$csv"
# radbake_perf's row: | backend | R^2 | texels | ms/shot | texel-shots/s | visibility | receivers | conservation | apply | ns | selection | to 1% | RSS |
row() {  # curve scene triangles perf-arguments...
  local curve=$1 scene=$2 triangles=$3; shift 3
  "$perf" "$@" --backends vulkan --cap 0.1 --header false |
    awk -F'|' -v c="$curve" -v s="$scene" -v t="$triangles" '{gsub(/ /, ""); sub(/\^2/, "", $3);
      printf "%s,%s,%s,%s,%s,%s,%s,%s,%s\n", c, s, t, $3, $4, $5, $7, $11, $14}' | tee -a "$csv"
}
row triangles cornell_box 32 scenes/cornell_box.glb --resolutions 512 --iterations 10
for d in $DETAILS; do
  "$build/tests/bench/radbake_atrium" --out "$work/atrium.glb" --detail "$d" --atlas 512 > "$work/atrium.txt"
  triangles=$(sed -n 's/^loader: \([0-9]*\) triangles.*/\1/p' "$work/atrium.txt")
  row triangles "atrium_detail_$d" "$triangles" "$work/atrium.glb" --resolutions 512 --iterations 3
done
for r in $RESOLUTIONS; do row texels cornell_box 32 scenes/cornell_box.glb --resolutions "$r" --iterations 5; done
echo
echo "| curve | scene | triangles | atlas | texels | ms / shot | visibility ms / map | receivers ns / texel-shot | peak RSS MiB |"
echo "|---|---|---|---|---|---|---|---|---|"
tail -n +2 "$csv" | awk -F, '{ line = "|"; for (i = 1; i <= NF; i++) line = line " " $i " |"; print line }'
