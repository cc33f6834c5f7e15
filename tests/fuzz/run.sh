#!/usr/bin/env bash
# Builds the libFuzzer targets with clang (ASan + UBSan on) and runs each for SECONDS (default 30)
# from a seed corpus: the repository's scenes and every input the fuzzer once crashed on
# (tests/fuzz/regressions). Exits 1 on any crash, leak, timeout or out-of-memory, leaving the
# input under OUT/artifacts; a new one belongs in tests/fuzz/regressions with its fix.
#   bash tests/fuzz/run.sh [SECONDS] [OUT]     (deploy/test.sh runs it for 30 s a target)
set -euo pipefail
seconds=${1:-30}
root=$(cd "$(dirname "$0")/../.." && pwd)
out=$(mkdir -p "${2:-$root/build/fuzz}" && cd "${2:-$root/build/fuzz}" && pwd)
rm -rf "$out/artifacts" "$out/corpus_loader" "$out/corpus_settings"
mkdir -p "$out/artifacts" "$out/corpus_loader" "$out/corpus_settings"

flags=(-std=c++20 -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined
       -I"$root/server/engine" -I"$root/server/common")
read -r -a exr <<<"$(pkg-config --cflags --libs OpenEXR)"
clang++ "${flags[@]}" "${exr[@]}" "$root/tests/fuzz/fuzz_loader.cpp" "$root/server/engine/scene_loader.cpp" \
  "$root/server/common/gltf_pack.cpp" "$root/server/common/image_io.cpp" \
  -ltinygltf -lmeshoptimizer -lpng -ljpeg "${exr[@]}" -o "$out/fuzz_loader" &
loader_build=$!
clang++ "${flags[@]}" "$root/tests/fuzz/fuzz_settings.cpp" "$root/server/engine/settings.cpp" \
  "$root/server/engine/error_model.cpp" -o "$out/fuzz_settings" &
settings_build=$!
wait "$loader_build"
wait "$settings_build"

cp "$root"/scenes/*.glb "$root"/tests/fuzz/regressions/* "$out/corpus_loader/"
printf 'quality=draft\nlightmap.resolution=64\n' >"$out/corpus_settings/draft"
printf 'environment=1,2,3\nsolver.patch_size=4\nquality.target_error=0.02\n' >"$out/corpus_settings/sky"
printf 'lightmap.two_sided=auto\nenvironment.map=/tmp/sky.exr\ngpu.batch=32\n' >"$out/corpus_settings/map"

status=0
for target in loader settings; do
  echo "fuzz: $target for ${seconds}s"
  if ! "$out/fuzz_$target" -max_total_time="$seconds" -seed=1 -max_len=65536 -rss_limit_mb=2048 -timeout=10 \
      -artifact_prefix="$out/artifacts/$target-" "$out/corpus_$target" 2>"$out/$target.log"; then
    echo "fuzz: $target FAILED; the input is in $out/artifacts, the report in $out/$target.log" >&2
    tail -40 "$out/$target.log" >&2
    status=1
  fi
  grep -E 'DONE' "$out/$target.log" || true
done
exit "$status"
