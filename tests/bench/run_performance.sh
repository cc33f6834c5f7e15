#!/usr/bin/env bash
# Measures the Cornell box on both backends at three atlas sizes, and the 138k-triangle atrium
# (tests/bench/atrium.cpp) on the vulkan backend, and writes the tables to docs/performance.md
# (between the BEGIN/END markers). Run by hand on the machine to record:
#   bash tests/bench/run_performance.sh [build/release]
# Each row runs in its own process, so its peak RSS is its own.
set -euo pipefail
cd "$(dirname "$0")/../.."
build=${1:-build/release}
cmake --preset release >/dev/null
cmake --build "$build" --target radbake_perf radbake_atrium >/dev/null
perf="$build/tests/bench/radbake_perf"
table=$(mktemp)
first=true
for res in 320 640 1280; do
  for backend in vulkan reference; do
    "$perf" scenes/cornell_box.glb --resolutions "$res" --backends "$backend" --header "$first" --cap "${CAP:-120}" >> "$table"
    first=false
  done
done
# The large scene: visibility cost per map grows with the triangles a shooter's pass draws.
atrium=$(mktemp --suffix=.glb)
"$build/tests/bench/radbake_atrium" --out "$atrium" >/dev/null
atrium_table=$(mktemp)
"$perf" "$atrium" --resolutions 512 --backends vulkan --iterations 5 --cap "${CAP:-120}" | sed 's/^| vulkan | 512^2/| vulkan | atrium 512^2/' > "$atrium_table"
machine="$(lscpu | sed -n 's/^Model name: *//p' | head -1), $(nproc) cores; device: $(vulkaninfo --summary 2>/dev/null | sed -n 's/^[[:space:]]*deviceName[[:space:]]*=[[:space:]]*//p' | head -1)"
python3 - "$table" "$machine" "$atrium_table" <<'PY'
import re, sys, datetime
table = open(sys.argv[1]).read()
atrium = open(sys.argv[3]).read()
doc = open("docs/performance.md").read()
block = f"<!-- BEGIN perf table -->\nMachine: {sys.argv[2]}. Measured {datetime.date.today()} by `bash tests/bench/run_performance.sh`.\n\n{table}<!-- END perf table -->"
doc = re.sub(r"<!-- BEGIN perf table -->.*<!-- END perf table -->", lambda m: block, doc, flags=re.S)
atrium_block = f"<!-- BEGIN atrium table -->\n{atrium}<!-- END atrium table -->"
doc = re.sub(r"<!-- BEGIN atrium table -->.*<!-- END atrium table -->", lambda m: atrium_block, doc, flags=re.S)
open("docs/performance.md", "w").write(doc)
PY
cat "$table" "$atrium_table"
rm -f "$atrium" "$table" "$atrium_table"
