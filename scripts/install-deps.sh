#!/usr/bin/env bash
# Installs the system packages hashbeam's build and tools need (Debian).
#   default:        what the build needs (a C compiler for blosc, inside vdb-rs)
#   --volumes:      also python3-openvdb, to regenerate volumes/ with scripts/make_volumes.py
set -euo pipefail
need=()
command -v cc >/dev/null 2>&1 || need+=(gcc)
command -v pkg-config >/dev/null 2>&1 || true
if [[ "${1:-}" == "--volumes" ]]; then
  /usr/bin/python3 -c 'import pyopenvdb, numpy' 2>/dev/null || need+=(python3-openvdb python3-numpy)
fi
if [[ ${#need[@]} -gt 0 ]]; then
  SUDO=""
  if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}"
fi
echo "system packages: ok"
