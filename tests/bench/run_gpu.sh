#!/usr/bin/env bash
# The bench on a machine with a GPU (issue 14 item 5), from the bundle tests/bench/gpu_bundle.sh
# made: the Cornell box's per-shot cost at 256^2, 1024^2 and 2048^2 (46k to 4.2M texels), the
# atrium's (138k triangles, 512^2), and a bake of the Cornell box to target error 2%, each one
# process, on the first discrete GPU (as the daemon chooses). Writes gpu_bench.md (the tables and
# the device), the bake's report.json and the log under $OUT (the device tool's folder; default
# ./gpu_out). About 3 minutes on an H100; QUICK=1 runs one small point, to try the bundle here.
#   bash tests/bench/run_gpu.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${OUT:-gpu_out}
mkdir -p "$out"
exec > >(tee "$out/log.txt") 2>&1
root=${RADBAKE_BUNDLE_ROOT:-/tmp/radbake_bundle}
rm -rf "$root" && mkdir -p "$root"
tar -C "$root" -xzf .gpu_bundle/radbake.tar.gz
bundle=$root/radbake
echo "bundle of commit $(cat "$bundle/commit"); host: $(uname -srm)"
# The NVIDIA driver's Vulkan manifest where the device notes put it, if the loader's search
# paths lack one.
for manifest in /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json /etc/vulkan/icd.d/nvidia_icd.json /usr/share/vulkan/icd.d/nvidia_icd.json; do
  if [ -z "${VK_DRIVER_FILES:-}" ] && [ -f "$manifest" ]; then export VK_DRIVER_FILES=$manifest; fi
done
echo "VK_DRIVER_FILES=${VK_DRIVER_FILES:-unset, the Vulkan loader searches its own paths}"
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader || true
# The bundle's loader and libraries first; then where drivers live, for the driver's own.
library_path=$bundle/lib:/usr/local/nvidia/lib64:/usr/lib/x86_64-linux-gnu:/lib/x86_64-linux-gnu:/usr/lib64
run() { "$bundle/lib/ld-linux-x86-64.so.2" --library-path "$library_path" "$bundle/bin/$@"; }

work=$(mktemp -d)
report=$out/gpu_bench.md
: > "$report"
if [ "${QUICK:-0}" = 1 ]; then resolutions="256"; target=0.1; else resolutions="256 1024 2048"; target=0.02; fi
run radbake-server bake scenes/cornell_box.glb --out "$work/cornell" --quiet --set "quality.target_error=$target"
cp "$work/cornell/report.json" "$out/cornell_report.json"
python3 - "$work/cornell/report.json" >> "$report" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
print(f"Device: {r['solver']['device']}. Cornell box, quality.target_error bake: {r['elapsed_ms']:.0f} ms in all, "
      f"solve {r['timings_ms']['solve']:.0f} ms, {r['visibility_maps']['maps']} maps; GPU ms per pass: "
      + ", ".join(f"{k} {v:.1f}" for k, v in r['gpu_pass_ms'].items() if k != 'batches') + "\n")
PY
header=true
for resolution in $resolutions; do
  run radbake_perf scenes/cornell_box.glb --resolutions "$resolution" --iterations 10 --backends vulkan --cap 0.1 --header "$header" | tee -a "$report"
  header=false
done
if [ "${QUICK:-0}" != 1 ]; then
  run radbake_atrium --out "$work/atrium.glb" --detail 1 --atlas 512 > "$work/atrium.txt"
  echo "atrium: $(sed -n 's/^loader: \([0-9]*\) triangles.*/\1/p' "$work/atrium.txt") triangles" | tee -a "$report"
  run radbake_perf "$work/atrium.glb" --resolutions 512 --iterations 4 --backends vulkan --cap 0.1 --header true | tee -a "$report"
fi
rm -rf "$work"
echo "wrote $report"
