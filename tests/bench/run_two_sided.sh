#!/usr/bin/env bash
# Issue 15's two-sided room, exported by Blender doubleSided and single-sided, baked with the
# default settings (lightmap.two_sided=auto) and with lightmap.two_sided=shared: prints each
# bake's time, shots and how the receivers rule treated the backs, and whether the doubleSided
# export's irradiance.exr equals the single-sided one's (docs/elements.md "Sidedness").
#   bash tests/bench/run_two_sided.sh [build/release]
set -euo pipefail
cd "$(dirname "$0")/../.."
build=${1:-build/release}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
blender -b --python tests/bench/two_sided_room.py -- "$work/double.glb" >/dev/null 2>&1
blender -b --python tests/bench/two_sided_room.py -- "$work/single.glb" --single >/dev/null 2>&1
for run in "double auto" "double shared" "single auto"; do
  set -- $run
  "$build/server/radbake-server" bake "$work/$1.glb" --out "$work/$1_$2" --quiet \
    --set lights.units=photometric --set lightmap.two_sided="$2" --set solver.max_seconds=300
  python3 - "$work/$1_$2/report.json" "$1 $2" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
receivers = next(d["reason"] for d in r["effects"] if d["effect"] == "receivers")
print(f"{sys.argv[2]:14s} {r['elapsed_ms'] / 1000:7.2f} s  shots {r['shots']:8d}  stop {r['stop_reason']}  "
      f"absorbed {r['energy_w']['absorbed']:.6f} W  two_sided {r['two_sided']}\n{'':14s} receivers: {receivers}")
PY
done
if oiiotool "$work/double_auto/irradiance.exr" "$work/single_auto/irradiance.exr" --diff >/dev/null 2>&1; then
  echo "double auto irradiance.exr == single auto irradiance.exr"
else
  oiiotool "$work/double_auto/irradiance.exr" "$work/single_auto/irradiance.exr" --diff || true
fi
