#!/usr/bin/env bash
# The main job: installs what radbake needs, builds the release preset, starts the daemon on
# loopback, submits the Cornell box with the client (live progress on the terminal), writes the
# lightmaps, preview, report and lit scene into out/cornell_box/, and stops the daemon.
# Extra arguments go to `radbake submit` (e.g. --set lightmap.resolution=512). The daemon also
# serves the web page (docs/web.md): its URL is printed; open it to watch the bake converge.
# RADBAKE_KEEP_SERVING=1 keeps the daemon (and the page) up after the bake until Ctrl-C.
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/setup-debian.sh
cmake --preset release >/dev/null
cmake --build --preset release -j "$(nproc)" --target radbake-server radbake
mkdir -p out
data=out/daemon-data
log=out/daemon.log
# Port 0: the daemon picks a free port and prints it, so a busy 8765 never breaks the job.
./build/release/server/radbake-server serve --listen 127.0.0.1:0 --data-dir "$data" >"$log" 2>&1 &
daemon=$!
stop_daemon() { kill -TERM "$daemon" 2>/dev/null && wait "$daemon" || true; }
trap stop_daemon EXIT
url=""
for _ in $(seq 1 600); do
  url=$(sed -n 's/^listening on \(http:.*\)$/\1/p' "$log")
  [ -n "$url" ] && break
  kill -0 "$daemon" 2>/dev/null || { cat "$log" >&2; exit 1; }
  sleep 0.1
done
[ -n "$url" ] || { echo "main-job: the daemon did not start; see $log" >&2; exit 1; }
echo "daemon:    $url (log: $log, jobs: $data)"
page=$(sed -n 's/^web page: //p' "$log")
echo "web page:  $page"
out=out/cornell_box
# A job's defaults: the preview preset, a 2% target error (docs/settings.md, docs/accuracy.md).
./build/release/client/radbake submit scenes/cornell_box.glb --server "$url" --name cornell_box \
  --wait --out "$out" "$@"
echo "lightmaps: $out/irradiance.exr $out/radiosity.exr"
echo "preview:   $out/preview.png"
echo "report:    $out/report.json   lit scene: $out/scene.glb"
if [ "${RADBAKE_KEEP_SERVING:-0}" = 1 ]; then
  echo "serving $url/ until Ctrl-C (RADBAKE_KEEP_SERVING=1)"
  wait "$daemon"
fi
