#!/bin/bash
# Where lavapipe's JIT code spends its time: runs COMMAND under perf with jit_dump.c preloaded,
# which copies the JIT code's pages DELAY seconds in (choose a run longer than that), then
# annotate.py maps the samples onto that code. Output and files in OUT (default /tmp/jit_profile).
#   bash tests/bench/jit_profile/run.sh [DELAY] -- COMMAND...
# e.g. bash tests/bench/jit_profile/run.sh 3 -- build/release/tests/bench/radbake_perf \
#        scenes/cornell_box.glb --resolutions 256 --iterations 100 --backends vulkan --cap 0.1
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
delay=3
if [ "${1:-}" != "--" ]; then delay=$1; shift; fi
[ "${1:-}" = "--" ] && shift
[ $# -gt 0 ] || { echo "usage: $0 [DELAY] -- COMMAND..." >&2; exit 2; }
command -v perf >/dev/null || { echo "needs perf (apt-get install linux-perf)" >&2; exit 2; }
out=${OUT:-/tmp/jit_profile}
rm -rf "$out" && mkdir -p "$out"
gcc -shared -fPIC -O1 -o "$out/jit_dump.so" "$here/jit_dump.c" -lpthread
JIT_DUMP_DELAY=$delay JIT_DUMP_DIR=$out LD_PRELOAD=$out/jit_dump.so perf record -q -o "$out/perf.data" "$@"
perf script -i "$out/perf.data" -F ip,dso 2>/dev/null > "$out/samples.txt"
python3 "$here/annotate.py" "$out" "$out/samples.txt"
