#!/usr/bin/env bash
# Installs bounce's build and test dependencies from Debian 12's packages. Idempotent: it runs
# apt-get only when a package is missing, and `apt-get update` only then.
set -euo pipefail

packages=(
  g++ cmake make
  pocl-opencl-icd ocl-icd-opencl-dev opencl-headers opencl-clhpp-headers clinfo
  libopenexr-dev catch2 libcli11-dev
  nlohmann-json3-dev libtinyobjloader-dev
  python3-numpy
  libembree-dev  # optional: the Embree peer of `bounce bench intersect`
  libpng-dev     # PNG previews of `bounce render`
  clang-14 libclang-rt-14-dev libomp-14-dev  # libFuzzer targets (scripts/fuzz.sh, tests/fuzz/)
)

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if ((${#missing[@]})); then
  echo "install-deps: installing ${missing[*]}"
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $sudo apt-get update -q
  $sudo apt-get install -y -q --no-install-recommends "${missing[@]}"
else
  echo "install-deps: all ${#packages[@]} packages present"
fi
