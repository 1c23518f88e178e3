#!/usr/bin/env bash
# Cost of adding a few groups to a large hloc file: `dedode merge BIG NEW -o BIG` (the first
# input extended: a byte copy of it plus NEW's groups, interop::AppendToCopyOf, which is also
# what the end of a resumed extract / match-pairs does) against `-o OTHER` (every group of
# both copied one by one, interop::MergeH5Files). Files written by h5py: IMAGES feature
# groups (KEYPOINTS keypoints, 128-d float16 descriptors) or PAIRS match groups (made once:
# delete OUT_DIR to make them again). Both commands probe their inputs (io/h5_probe.h) first.
# Usage: bash scripts/benchmarks/merge_bench.sh [OUT_DIR]   (env: DEDODE, IMAGES, KEYPOINTS, PAIRS, RUNS)
set -euo pipefail
out=${1:-out/merge_bench}
dedode=${DEDODE:-build/src/dedode/dedode}
mkdir -p "$out"
[ -f "$out/matches_new.h5" ] || IMAGES=${IMAGES:-2000} KEYPOINTS=${KEYPOINTS:-2000} PAIRS=${PAIRS:-50000} OUT="$out" /usr/bin/python3 - <<'PY'
import os, h5py, numpy as np
out, n, k, p = os.environ["OUT"], int(os.environ["IMAGES"]), int(os.environ["KEYPOINTS"]), int(os.environ["PAIRS"])
rng = np.random.default_rng(0)
def feats(f, name):
    g = f.create_group(name)
    g["keypoints"] = rng.random((k, 2), np.float32) * 640
    g["descriptors"] = rng.standard_normal((128, k)).astype(np.float16)
    g["scores"] = rng.random(k, np.float32)
    g["image_size"] = np.array([640, 480])
def match(f, name):
    g = f.create_group(name)
    g["matches0"] = rng.integers(-1, 1000, 1000).astype(np.int32)
    g["matching_scores0"] = rng.random(1000, np.float32).astype(np.float16)
with h5py.File(f"{out}/features.h5", "w") as f:
    for i in range(n): feats(f, f"scene/{i:06d}.jpg")
with h5py.File(f"{out}/features_new.h5", "w") as f:
    for i in range(16): feats(f, f"scene/new{i:03d}.jpg")
with h5py.File(f"{out}/matches.h5", "w") as f:
    for i in range(p): match(f, f"a{i // 50:05d}.jpg/b{i:06d}.jpg")
with h5py.File(f"{out}/matches_new.h5", "w") as f:
    for i in range(256): match(f, f"new{i // 16:03d}.jpg/b{i:06d}.jpg")
PY
for kind in features matches; do
  ls -l "$out/$kind.h5" | awk '{printf "%s: %.1f MB\n", $NF, $5 / 1e6}'
  for run in $(seq "${RUNS:-3}"); do
    cp "$out/$kind.h5" "$out/$kind.ext.h5" && sync  # no write-back of the copy during the timing
    s=$(date +%s.%N); "$dedode" merge "$out/$kind.ext.h5" "$out/${kind}_new.h5" -o "$out/$kind.ext.h5" > /dev/null
    e=$(date +%s.%N); "$dedode" merge "$out/$kind.h5" "$out/${kind}_new.h5" -o "$out/$kind.rebuilt.h5" > /dev/null
    r=$(date +%s.%N)
    echo "$kind run $run: extend (-o = first input) $(awk "BEGIN{print $e - $s}") s, rebuild (-o another file) $(awk "BEGIN{print $r - $e}") s"
  done
done
