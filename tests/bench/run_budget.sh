#!/bin/bash
# The budgets' memory model against measured peak resident sets (issue 19 item 2): for each case,
# `radbake-server estimate` and the peak RSS of `radbake-server bake` (two iterations; the peak
# is reached in set-up and the first batch). Prints a markdown table for docs/reliability.md.
#   tests/bench/run_budget.sh [BUILD_DIR]   (default build/release)
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=${1:-build/release}/server/radbake-server
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
ATRIUM=${ATRIUM:-}
if [ -z "$ATRIUM" ] && [ -x "${1:-build/release}/tests/bench/radbake_atrium" ]; then
  ATRIUM=$OUT/atrium.glb
  "${1:-build/release}/tests/bench/radbake_atrium" --out "$ATRIUM" > /dev/null
fi
echo "| scene | settings | texels at most | triangles | estimate MiB | peak RSS MiB | RSS / estimate |"
echo "|---|---|---|---|---|---|---|"
run() {
  local scene=$1; shift
  local sets=()
  for kv in "$@"; do sets+=(--set "$kv"); done
  local estimate
  estimate=$("$BIN" estimate "$scene" "${sets[@]}")
  rm -rf "$OUT/bake"
  /usr/bin/time -f "%M" -o "$OUT/rss" "$BIN" bake "$scene" --out "$OUT/bake" --quiet "${sets[@]}" --set solver.max_iterations=2
  python3 - "$estimate" "$(cat "$OUT/rss")" "$(basename "$scene")" "$*" <<'PY'
import json, sys
e = json.loads(sys.argv[1]); rss_kib = int(sys.argv[2])
est = e["memory_bytes"] / 2**20; rss = rss_kib / 1024
print(f"| {sys.argv[3]} | {sys.argv[4]} | {e['texels']} | {e['triangles']} | {est:.0f} | {rss:.0f} | {rss / est:.2f} |")
PY
}
for r in 256 512 1024 2048; do run scenes/cornell_box.glb lightmap.resolution=$r; done
run scenes/cornell_box.glb lightmap.resolution=512 gpu.visibility_resolution=1024
run scenes/cornell_box.glb lightmap.resolution=512 solver.backend=reference
if [ -n "$ATRIUM" ]; then run "$ATRIUM" lightmap.resolution=512; fi
