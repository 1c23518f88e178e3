#!/usr/bin/env bash
# CI: the cluster examples (examples/cluster/) run as a launcher would run them, with its
# variables set by hand on local processes (no cluster needed):
#   1. the pipeline: 3 extract tasks of a Slurm array job (SLURM_ARRAY_TASK_*), the merge, 3 match
#      tasks of a Kubernetes Indexed Job (JOB_COMPLETION_INDEX + DEDODE_SHARD_COUNT), then merge +
#      COLMAP database + mapper; the merged features equal a one-process extract;
#   2. slurm_train.sbatch's step: 2 training processes as an srun step (2 "nodes"), which find
#      their ranks and the rendezvous in SLURM_* alone.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$(pwd)
export DEDODE="$ROOT/${BUILD_DIR:-build}/src/dedode/dedode"
SHARED=${DEDODE_SHARED_DIR:-$ROOT/../shared}
W=$(mktemp -d)
# On a failure, the logs of the steps (each step writes one) before the folder goes.
trap 'rc=$?; if [ $rc -ne 0 ]; then for l in "$W"/*.log "$W"/out/*.log; do [ -f "$l" ] && { echo "== $l"; tail -n 15 "$l"; }; done; fi; rm -rf "$W"' EXIT
unset SLURM_ARRAY_TASK_ID JOB_COMPLETION_INDEX RANK WORLD_SIZE MASTER_ADDR MASTER_PORT SLURM_STEP_ID
"$DEDODE" synth --out "$W/data" --textures "$SHARED/datasets/photos/train" --num-scenes 2 --num-images 6 \
  --size 320x240 --seed 3 > "$W/synth.log"
mapfile -t scenes < <(ls "$W/data/Undistorted_SfM")
images="$W/data/Undistorted_SfM/${scenes[0]}/images"
out="$W/out"
export DEDODE_FLAGS="--detector S --descriptor S --size 320x240 -n 1000"
step="bash $ROOT/examples/cluster/pipeline_step.sh"

pids=()
for t in 0 1 2; do
  SLURM_ARRAY_TASK_ID=$t SLURM_ARRAY_TASK_MIN=0 SLURM_ARRAY_TASK_MAX=2 SLURM_ARRAY_TASK_COUNT=3 \
    $step extract "$images" "$out" > "$W/extract-$t.log" 2>&1 &
  pids+=($!)
done
for p in "${pids[@]}"; do wait "$p"; done
$step merge-features "$out" > "$W/merge.log"
pids=()
for t in 0 1 2; do
  JOB_COMPLETION_INDEX=$t DEDODE_SHARD_COUNT=3 $step match "$out" > "$W/match-$t.log" 2>&1 &
  pids+=($!)
done
for p in "${pids[@]}"; do wait "$p"; done
$step finish "$images" "$out" > "$W/finish.log" 2>&1
grep -h "shard" "$W"/extract-*.log "$W"/match-*.log | sed 's/^/  /'
# One process, for comparison (byte for byte in the datasets).
# shellcheck disable=SC2086
"$DEDODE" extract "$images" -o "$W/one.h5" $DEDODE_FLAGS > /dev/null 2>&1
/usr/bin/python3 - "$out/features.h5" "$W/one.h5" "$out/matches.h5" <<'PY'
import sys, h5py, numpy as np
a, b, m = (h5py.File(p, "r") for p in sys.argv[1:])
def datasets(f):
    out = {}
    f.visititems(lambda k, v: out.__setitem__(k, v[()]) if isinstance(v, h5py.Dataset) else None)
    return out
da, db = datasets(a), datasets(b)
assert sorted(da) == sorted(db) and len(da) >= 6 * 3, (sorted(da), sorted(db))
for k in da:
    assert da[k].dtype == db[k].dtype and da[k].tobytes() == db[k].tobytes(), k
pairs = [k for k in datasets(m) if k.endswith("matches0")]
assert len(pairs) == 15, len(pairs)  # 6 images: every pair once
print("cluster_examples: merged shards equal one process (%d datasets), %d pairs matched" % (len(da), len(pairs)))
PY
test -s "$out/database.db"
if command -v colmap >/dev/null 2>&1; then
  test -e "$out/sparse/0/images.bin" || { cat "$out/mapper.log"; exit 1; }
  echo "cluster_examples: COLMAP mapper reconstructed $out/sparse/0"
fi

cat > "$W/train.json" <<JSON
{"preset": "tiny", "batch_size": 2, "num_pairs": 4, "progress": false, "log_every": 1, "eval_every": 0,
 "eval_pairs": 0, "checkpoint_every": 0, "batchnorm_train": false,
 "loss": {"num_matches": 128, "inlier_samples": 1024},
 "data": {"data_root": "$W/data", "test_scenes": ["${scenes[1]}"], "width": 64, "height": 64, "shake": 4,
          "max_detections": 300}}
JSON
job=$(( ($$ % 19000) + 1 ))
pids=()
for r in 0 1; do
  SLURM_STEP_ID=0 SLURM_PROCID=$r SLURM_NTASKS=2 SLURM_STEP_NUM_TASKS=2 SLURM_LOCALID=0 \
    SLURM_STEP_NODELIST='127.0.0.[1-2]' SLURM_JOB_ID=$job CONFIG="$W/train.json" OUT="$W/train" DEVICE=cpu \
    DEDODE_TRAIN_FLAGS="--threads 1" bash "$ROOT/examples/cluster/train_step.sh" > "$W/train-$r.log" 2>&1 &
  pids+=($!)
done
for p in "${pids[@]}"; do wait "$p" || { cat "$W"/train-*.log; exit 1; }; done
grep -h "from the slurm environment" "$W"/train-*.log | sed 's/^/  /'
test -s "$W/train/dedode_detector_tiny.pth"
echo "cluster_examples: 2-process srun-style training: $(grep -h 'trained steps' "$W/train-0.log")"
