#!/usr/bin/env bash
# What accuracy costs in time: runs radbake_accuracy (every scene, the sweep, the presets and one
# bake's convergence), then draws the plots and writes the tables into docs/accuracy.md (between
# the BEGIN/END markers) and the CSVs and PNGs into docs/accuracy/. Run by hand on an idle machine:
#   bash tests/bench/run_accuracy.sh [build/release]
# Draws with gnuplot (Debian's gnuplot-nox, installed here when missing).
set -euo pipefail
cd "$(dirname "$0")/../.."
if ! command -v gnuplot >/dev/null; then
  sudo=""; [ "$(id -u)" -ne 0 ] && sudo="sudo"
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends gnuplot-nox >/dev/null
fi
build=${1:-build/release}
cmake --preset release >/dev/null
cmake --build "$build" --target radbake_accuracy >/dev/null
out=docs/accuracy
mkdir -p "$out"
if [ -z "${REUSE:-}" ]; then
  "$build/tests/bench/radbake_accuracy" --out "$out" --presets --targets
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
machine="$(lscpu | sed -n 's/^Model name: *//p' | head -1), $(nproc) cores; device: $(vulkaninfo --summary 2>/dev/null | sed -n 's/^[[:space:]]*deviceName[[:space:]]*=[[:space:]]*//p' | head -1)"
python3 tests/bench/accuracy_report.py "$out" "$work" "$machine"
gnuplot "$work/plots.gp"
echo "wrote $out/*.png and docs/accuracy.md"
