#!/usr/bin/env bash
# Prints the Debian packages that hold the shared libraries the given binaries load (ldd), one a
# line: what the runtime image installs (deploy/container/Containerfile), so that the list
# follows the build's link line (a new dependency, e.g. libnats, comes along by itself).
# Vulkan is not among them: vulkan.hpp dlopen()s libvulkan.so.1, so the Containerfile names
# libvulkan1 and the drivers itself.
set -euo pipefail
[ $# -gt 0 ] || { echo "usage: $0 BINARY..." >&2; exit 2; }
for binary in "$@"; do
  ldd "$binary" | awk '$2 == "=>" && $3 ~ /^\// { print $3 }'
done | sort -u | while read -r library; do
  real=$(readlink -f "$library")
  # Debian 12 has a merged /usr: a library may be known to dpkg under /usr/lib or under /lib.
  owner=$(dpkg-query -S "$real" 2>/dev/null || dpkg-query -S "${real#/usr}" 2>/dev/null ||
          dpkg-query -S "$library" 2>/dev/null) ||
    { echo "runtime-packages: no Debian package holds $library" >&2; exit 1; }
  echo "${owner%%:*}"
done | sort -u
