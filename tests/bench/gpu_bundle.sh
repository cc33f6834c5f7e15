#!/usr/bin/env bash
# Packs what tests/bench/run_gpu.sh runs on a machine with a GPU (issue 14 item 5: the bench on
# a discrete GPU, when a task is lent one; docs/performance.md): radbake-server, radbake_perf and
# radbake_atrium, stripped, with every shared library they load and the dynamic loader itself,
# so they run on whatever Linux that machine has (its own libc is not used). The Vulkan loader
# comes along too; the GPU's driver is that machine's. Writes .gpu_bundle/radbake.tar.gz (ignored
# by git; about 28 MiB), to be carried to that machine:
#   bash tests/bench/gpu_bundle.sh [build/release]
#   then, with the device tool: run(command="bash tests/bench/run_gpu.sh", carry=[".gpu_bundle"])
set -euo pipefail
cd "$(dirname "$0")/../.."
build=${1:-build/release}
cmake --build "$build" --target radbake-server radbake_perf radbake_atrium >/dev/null
stage=$(mktemp -d)
trap 'rm -rf "$stage"' EXIT
mkdir -p "$stage/radbake/bin" "$stage/radbake/lib"
binaries=("$build/server/radbake-server" "$build/tests/bench/radbake_perf" "$build/tests/bench/radbake_atrium")
for binary in "${binaries[@]}"; do
  strip -o "$stage/radbake/bin/$(basename "$binary")" "$binary"
  # Every library the dynamic loader resolves for it, and the loader itself (ldd's line
  # /lib64/ld-linux-x86-64.so.2, the name run_gpu.sh calls it by); the vdso has no file.
  ldd "$binary" | awk '$2 == "=>" && $3 ~ /^\// {print $3} $1 ~ /^\// {print $1}' >> "$stage/libraries"
done
# The Vulkan loader, which vulkan.hpp opens at run time, so ldd does not list it.
echo /usr/lib/x86_64-linux-gnu/libvulkan.so.1 >> "$stage/libraries"
sort -u "$stage/libraries" | while read -r library; do
  cp -L "$library" "$stage/radbake/lib/$(basename "$library")"
done
git rev-parse HEAD > "$stage/radbake/commit"
mkdir -p .gpu_bundle
tar -C "$stage" -czf .gpu_bundle/radbake.tar.gz radbake
echo ".gpu_bundle/radbake.tar.gz: $(du -h .gpu_bundle/radbake.tar.gz | cut -f1), $(ls "$stage/radbake/lib" | wc -l) libraries, commit $(cat "$stage/radbake/commit")"
