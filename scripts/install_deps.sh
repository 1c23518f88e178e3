#!/usr/bin/env bash
# Installs every build and test dependency of dedode-cpp from Debian 12 packages.
# Idempotent: re-running it only installs what is missing. Needs root (or sudo).
set -euo pipefail
PKGS=(
  build-essential cmake ninja-build ccache pkg-config
  libtorch-dev libopenblas0 libgloo-dev libdnnl-dev
  libopencv-dev libhdf5-dev libsqlite3-dev zlib1g-dev libcurl4-openssl-dev
  libcli11-dev nlohmann-json3-dev libspdlog-dev
  libgtest-dev libgmock-dev googletest libbenchmark-dev
  python3-numpy python3-torch python3-h5py colmap
  python3-dev pybind11-dev python3-pytest python3-pip python3-setuptools python3-wheel
  clang-14 libclang-rt-14-dev
)
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install_deps: all ${#PKGS[@]} packages present"
  exit 0
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "install_deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
