#!/usr/bin/env bash
# Installs every Debian 12 package radbake needs to build, test and run.
# Idempotent: packages already present are not touched, and nothing is printed for them.
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config
  clang libclang-rt-14-dev
  libvulkan-dev mesa-vulkan-drivers vulkan-validationlayers vulkan-tools
  glslang-tools glslang-dev
  libtinygltf-dev nlohmann-json3-dev
  libopenexr-dev libpng-dev libjpeg-dev openimageio-tools
  libboost-all-dev
  libembree-dev
  libeigen3-dev
  libmeshoptimizer-dev gltfpack
  libgtest-dev libgmock-dev libbenchmark-dev
  libcli11-dev
  protobuf-compiler libprotobuf-dev libssl-dev openssl
  libnats-dev nats-server
  python3 python3-yaml
  chromium
)
# Node.js (18 or newer) and npm build and test the web page (web/). A machine
# that already has them, e.g. from NodeSource, keeps its own: Debian's npm would conflict with it.
command -v node >/dev/null || packages+=(nodejs)
command -v npm >/dev/null || packages+=(npm)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
[ ${#missing[@]} -eq 0 ] && exit 0

sudo=""
[ "$(id -u)" -ne 0 ] && sudo="sudo"
echo "setup-debian: installing ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -qq
$sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
