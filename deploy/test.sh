#!/usr/bin/env bash
# Installs what radbake needs, builds the Debug preset (AddressSanitizer + UBSan) and runs every
# test, then the fuzz targets for 30 s each (tests/fuzz/run.sh, clang). This is the README's test
# command and what CI runs.
set -euo pipefail
cd "$(dirname "$0")/.."
bash deploy/setup-debian.sh
cmake --preset debug
cmake --build --preset debug -j "$(nproc)"
ctest --preset debug -j "$(nproc)"
bash tests/fuzz/run.sh 30
