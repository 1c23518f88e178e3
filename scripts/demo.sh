#!/usr/bin/env bash
# The main job: installs dependencies, builds, and matches two images with `dedode match`,
# writing out/matches.png and out/matches.json.
#   bash scripts/demo.sh [IMAGE_A IMAGE_B]
# With the official weights in $DEDODE_WEIGHTS_DIR or ~/.cache/dedode (see README) they are
# used; otherwise the random-weight parity checkpoints from ../shared/fixtures/reference
# stand in, so the pipeline runs (the matches then mean nothing).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh
bash scripts/build.sh
REF=${DEDODE_SHARED_DIR:-../shared}/fixtures/reference
A=${1:-$REF/im_A.jpg}
B=${2:-$REF/im_B.jpg}
DET=dedode_detector_L_v2.pth
DESC=dedode_descriptor_B.pth
have() { [ -f "$1" ] || [ -f "${DEDODE_WEIGHTS_DIR:-/nonexistent}/$1" ] || [ -f "$HOME/.cache/dedode/$1" ]; }
if ! have "$DET" || ! have "$DESC"; then
  echo "demo: official weights not found; using the random-weight fixture checkpoints"
  DET=$REF/detector_L_random.pth
  DESC=$REF/descriptor_B_random.pth
fi
mkdir -p out
./build/src/dedode/dedode match "$A" "$B" --detector "$DET" --descriptor "$DESC" \
  -o out/matches.json --viz out/matches.png
echo "demo: wrote out/matches.png and out/matches.json"
