#!/usr/bin/env bash
# One step of the sharded extract -> match -> COLMAP pipeline. The launchers' files run it:
# slurm_submit.sh (Slurm array jobs), k8s_pipeline.yaml (Kubernetes Indexed Jobs). Sharded
# steps take their shard from the environment (`--shard auto`: SLURM_ARRAY_TASK_ID /
# JOB_COMPLETION_INDEX + DEDODE_SHARD_COUNT) and write their own part file; the merge
# steps join them (the same datasets as one process would write). Every step is resumable:
# rerun a failed task and it skips what is done.
#
#   pipeline_step.sh extract IMAGES OUT     # array task: OUT/features-<task>.h5
#   pipeline_step.sh merge-features OUT     # one task:   OUT/features.h5
#   pipeline_step.sh match OUT              # array task: OUT/matches-<task>.h5 (exhaustive pairs, this shard)
#                                           #   and OUT/pairs-<task>.txt (the whole pair list)
#   pipeline_step.sh finish IMAGES OUT      # one task:   OUT/matches.h5, OUT/database.db; with colmap on PATH
#                                           #   also its geometric verification and OUT/sparse (mapper)
#
# $DEDODE: the dedode binary (default: dedode on PATH); $DEDODE_FLAGS: extra extract flags
# (e.g. "--detector L --descriptor B --size 1024x768").
set -euo pipefail
DEDODE=${DEDODE:-dedode}
task=${SLURM_ARRAY_TASK_ID:-${JOB_COMPLETION_INDEX:-}}
step=${1:?step: extract | merge-features | match | finish}
shift
case "$step" in
  extract)
    images=${1:?IMAGES}; out=${2:?OUT}
    mkdir -p "$out"
    # shellcheck disable=SC2086  # DEDODE_FLAGS is a list of flags
    "$DEDODE" extract "$images" -o "$out/features-${task:?not an array task}.h5" --shard auto ${DEDODE_FLAGS:-}
    ;;
  merge-features)
    out=${1:?OUT}
    "$DEDODE" merge "$out"/features-*.h5 -o "$out/features.h5"
    ;;
  match)
    out=${1:?OUT}
    "$DEDODE" match-pairs --features "$out/features.h5" --pairs exhaustive --matcher "${DEDODE_MATCHER:-dual-softmax}" \
      -o "$out/matches-${task:?not an array task}.h5" --shard auto --pairs-out "$out/pairs-$task.txt"
    ;;
  finish)
    images=${1:?IMAGES}; out=${2:?OUT}
    "$DEDODE" merge "$out"/matches-*.h5 -o "$out/matches.h5"
    "$DEDODE" colmap --images "$images" --features "$out/features.h5" --matches "$out/matches.h5" \
      --database "$out/database.db" --overwrite
    if command -v colmap >/dev/null 2>&1; then
      # Geometric verification of the imported matches (every shard wrote the whole pair list), then SfM.
      pairs=$(ls "$out"/pairs-*.txt | head -n 1)
      colmap matches_importer --database_path "$out/database.db" --match_list_path "$pairs" --match_type pairs \
        --SiftMatching.use_gpu 0 --SiftMatching.min_num_inliers 15 > "$out/verify.log" 2>&1
      mkdir -p "$out/sparse"
      colmap mapper --database_path "$out/database.db" --image_path "$images" --output_path "$out/sparse" \
        --Mapper.num_threads "${SLURM_CPUS_PER_TASK:-$(nproc)}" > "$out/mapper.log" 2>&1
    fi
    ;;
  *)
    echo "pipeline_step.sh: unknown step '$step' (extract, merge-features, match, finish)" >&2
    exit 2
    ;;
esac
