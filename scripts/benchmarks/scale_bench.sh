#!/usr/bin/env bash
# Scale changes: the zoom benchmark (`eval homography --zoom`: 48 pairs of photos/heldout
# zoomed in or out by 1-4x, 4 bins) for single-scale and pyramid extraction (`--scales`),
# with dual-softmax and LightGlue, OpenCV SIFT as the anchor; then the upright held-out
# pairs and the generated 3D scenes with the pyramid, to show what it costs where the scale
# does not change. Numbers in docs/MODEL.md (*Scale changes*) and docs/BENCHMARKS.md.
#   bash scripts/benchmarks/scale_bench.sh                # the bundled S, ~30 min on 2 cores
#   DET=L DESC=B OUT=out/scale_LB bash scripts/benchmarks/scale_bench.sh
# PYRAMID: the --scales of the pyramid rows (default 1,0.71,0.5). ONLY=zoom skips the rest.
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=./build/src/dedode/dedode
SHARED=${DEDODE_SHARED_DIR:-../shared}
OUT=${OUT:-out/scale_bench}
M=(--detector "${DET:-S}" --descriptor "${DESC:-S}")
PYRAMID=${PYRAMID:-1,0.71,0.5}
HELDOUT="$SHARED/datasets/photos/heldout"
mkdir -p "$OUT"
zoom() {  # $1 = tag, then the flags
  local tag=$1
  shift
  echo "== zoom benchmark: $tag"
  "$BIN" eval homography --synthetic-from "$HELDOUT" --num-pairs 48 --zoom "${M[@]}" "$@" -o "$OUT/zoom_$tag.json"
}
zoom single_dual_softmax --methods dedode,sift --matcher dual-softmax
zoom pyramid_dual_softmax --methods dedode --matcher dual-softmax --scales "$PYRAMID"
zoom single_lightglue --methods dedode --matcher lightglue
zoom pyramid_lightglue --methods dedode --matcher lightglue --scales "$PYRAMID"
[ "${ONLY:-}" = zoom ] && exit 0
echo "== upright held-out homography pairs (50), pyramid"
"$BIN" eval homography --synthetic-from "$HELDOUT" --num-pairs 50 "${M[@]}" --matcher dual-softmax --methods dedode \
  --scales "$PYRAMID" -o "$OUT/upright_pyramid.json"
echo "== pose AUC on generated scenes textured with held-out photos (4 scenes, 60 pairs), pyramid"
SYN=out/ablation/synth_heldout
[ -f "$SYN/pairs_calibrated.txt" ] || "$BIN" synth --out "$SYN" --textures "$HELDOUT" \
  --num-scenes 4 --num-images 6 --size 640x480 --seed 7000
"$BIN" eval megadepth1500 --data-root "$SYN" --pairs "$SYN/pairs_calibrated.txt" "${M[@]}" --matcher dual-softmax \
  -n 5000 --scales "$PYRAMID" --no-progress -o "$OUT/synth_pose_pyramid.json"
