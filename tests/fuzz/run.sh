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
rm -rf "$out/artifacts" "$out"/corpus_*
mkdir -p "$out/artifacts" "$out/corpus_loader" "$out/corpus_settings" "$out/corpus_http" "$out/corpus_wire" "$out/proto"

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
clang++ "${flags[@]}" -I"$root/server/service" "$root/tests/fuzz/fuzz_http.cpp" "$root/server/service/http_util.cpp" -o "$out/fuzz_http" &
http_build=$!
protoc --cpp_out="$out/proto" -I"$root/proto" "$root/proto/radbake.proto"
clang++ "${flags[@]}" -I"$root/proto" -I"$out/proto" "$root/tests/fuzz/fuzz_wire.cpp" "$root/proto/wire.cpp" "$out/proto/radbake.pb.cc" \
  -lprotobuf -o "$out/fuzz_wire" &
wire_build=$!
wait "$loader_build"
wait "$settings_build"
wait "$http_build"
wait "$wire_build"

cp "$root"/scenes/*.glb "$root"/tests/fuzz/regressions/* "$out/corpus_loader/"
printf 'quality=draft\nlightmap.resolution=64\n' >"$out/corpus_settings/draft"
printf 'environment=1,2,3\nsolver.patch_size=4\nquality.target_error=0.02\n' >"$out/corpus_settings/sky"
printf 'lightmap.two_sided=auto\nenvironment.map=/tmp/sky.exr\ngpu.batch=32\n' >"$out/corpus_settings/map"

# Requests: target, Content-Type and body, a line each (fuzz_http.cpp).
printf '/v1/jobs?state=DONE&page_size=20&page_token=abc\nmultipart/form-data; boundary=XyZ\n--XyZ\r\nContent-Disposition: form-data; name="spec"\r\nContent-Type: application/json\r\n\r\n{"name":"a"}\r\n--XyZ\r\nContent-Disposition: form-data; name="scene"; filename="s.glb"\r\nContent-Type: model/gltf-binary\r\n\r\nglTF\r\n--XyZ--\r\n' >"$out/corpus_http/multipart"
printf '/v1/jobs/j-1/events?preview=half&preview_hz=0.5&preview_size=64\nmultipart/form-data; boundary="a b"\n--a b\r\nContent-Disposition: form-data; name="environment"; filename="sky.exr"\r\n\r\nv/1\x01\r\n--a b--' >"$out/corpus_http/events"
printf '/v1/jobs/%%E2%%9C%%93?x=a+b%%20c&x=2\ntext/plain\n' >"$out/corpus_http/percent"

# What crosses the wire: a spec, an event, a preview frame (fuzz_wire.cpp).
printf '{"name":"kitchen","priority":3,"settings":{"quality":"draft","lightmap.resolution":"128"}}' >"$out/corpus_wire/spec"
printf '{"progress":{"iteration":12,"residual":0.25,"shots":40}}' >"$out/corpus_wire/progress"
printf '{"status":{"id":"j-1","state":"RUNNING","name":"a","error":{"code":"disk_full","message":"m"}}}' >"$out/corpus_wire/status"
printf 'RBPV\x01\x00\x02\x00\x40\x00\x00\x00\x40\x00\x00\x00\x0c\x00\x00\x00\x00\x00\x00\x00\x00\x00\x80\x3e\x00\x00\x80\x3fpayload' >"$out/corpus_wire/preview"

status=0
for target in loader settings http wire; do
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
