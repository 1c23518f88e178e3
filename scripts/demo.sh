#!/usr/bin/env bash
# The main job: installs dependencies, builds, and matches two images with `dedode match`,
# writing out/matches.png (the matches that pass a 1 px fundamental-matrix RANSAC) and
# out/matches.json, and printing how many matches pass that check.
#   bash scripts/demo.sh [IMAGE_A IMAGE_B]
# Default pair: graf 1 -> 3 (real photographs of a planar scene under a ~40 degree
# viewpoint change; held out from training). Models: the official DeDoDe v2 detector L +
# descriptor B when found in $DEDODE_WEIGHTS_DIR or ~/.cache/dedode (see README), otherwise
# the compact model S bundled in models/ (docs/MODEL.md; weak on strong 3D scale changes such
# as the official im_A/im_B pair); `dedode match` says on one line which one runs.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install_deps.sh
bash scripts/build.sh
PAIR=${DEDODE_SHARED_DIR:-../shared}/fixtures/homography
A=${1:-$PAIR/graf1.png}
B=${2:-$PAIR/graf3.png}
mkdir -p out
./build/src/dedode/dedode match "$A" "$B" --detector auto --descriptor auto --fundamental-px 1 \
  -o out/matches.json --viz out/matches.png
echo "demo: wrote out/matches.png and out/matches.json"
