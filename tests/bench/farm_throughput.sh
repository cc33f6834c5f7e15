#!/usr/bin/env bash
# Jobs per minute of small bakes: a lone daemon with 1 and N GPU contexts, then farms of 1 and N
# daemons on one nats-server, all on this machine, one after the other in one run (docs/farm.md,
# "Measured").
#
#   tests/bench/farm_throughput.sh [BUILD_DIR] [JOBS] [DAEMONS]
#
# Each configuration gets the same JOBS submissions of the Cornell box (32 x 32 atlas, 5% residual,
# each with its own Idempotency-Key), submitted at once through the first daemon; the time runs from
# the first submission to the last job finished, as a farm's user sees it.
set -euo pipefail
cd "$(dirname "$0")/../.."
build=${1:-build/release}
jobs=${2:-30}
daemons=${3:-3}
server=$build/server/radbake-server
scene=scenes/cornell_box.glb
nats=$(command -v nats-server || echo /usr/sbin/nats-server)
work=$(mktemp -d)
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill -9 "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT

start_daemon() {  # NAME [ARGS...]: starts it; its port in $port
  local name=$1
  shift
  "$server" serve --listen 127.0.0.1:0 --data-dir "$work/$name" "$@" >"$work/$name.out" 2>"$work/$name.err" &
  pids+=($!)
  for _ in $(seq 600); do
    if grep -q "listening on" "$work/$name.out" 2>/dev/null; then
      port=$(sed -n 's|.*listening on http://127.0.0.1:\([0-9]*\).*|\1|p' "$work/$name.out")
      return
    fi
    sleep 0.05
  done
  echo "daemon $name did not start: $(cat "$work/$name.err")" >&2
  exit 1
}

run() {  # LABEL PORT: submits $jobs jobs to PORT, waits for all, prints jobs per minute
  local label=$1 port=$2 ids=() start end
  start=$(date +%s.%N)
  for i in $(seq "$jobs"); do
    ids+=("$(curl -s -X POST -H 'Content-Type: model/gltf-binary' -H "Idempotency-Key: bench-$$-$RANDOM-$i" \
      --data-binary @"$scene" "http://127.0.0.1:$port/v1/jobs?lightmap.resolution=32&solver.stop_residual=0.05" |
      python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')")
  done
  for id in "${ids[@]}"; do
    while ! curl -s "http://127.0.0.1:$port/v1/jobs/$id" | grep -q '"state": *"\(CONVERGED\|STOPPED\|FAILED\|CANCELLED\)"'; do sleep 0.1; done
  done
  end=$(date +%s.%N)
  python3 -c "print(f'{\"$label\":<28} {$jobs} jobs in {$end-$start:6.1f} s: {60*$jobs/($end-$start):6.1f} jobs/min')"
}

start_daemon lone
run "lone daemon (own queue)" "$port"
kill -TERM "${pids[-1]}"; wait "${pids[-1]}" 2>/dev/null || true
start_daemon lone-n --gpu-contexts "$daemons"
run "lone daemon, $daemons contexts" "$port"
kill -TERM "${pids[-1]}"; wait "${pids[-1]}" 2>/dev/null || true

"$nats" -js -sd "$work/nats" -a 127.0.0.1 -p 14222 >"$work/nats.out" 2>"$work/nats.err" &
pids+=($!)
for _ in $(seq 200); do grep -q "Server is ready" "$work/nats.err" && break; sleep 0.05; done

start_daemon farm1-a --queue nats://127.0.0.1:14222 --daemon-name farm1-a
run "farm of 1 daemon" "$port"
kill -TERM "${pids[-1]}"; wait "${pids[-1]}" 2>/dev/null || true

first=""
for d in $(seq "$daemons"); do
  start_daemon "farm$daemons-$d" --queue nats://127.0.0.1:14222 --daemon-name "farm$daemons-$d"
  first=${first:-$port}
done
run "farm of $daemons daemons" "$first"
