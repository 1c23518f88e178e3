#!/usr/bin/env bash
# Submits the sharded pipeline to Slurm as four dependent jobs: an array job of N extract
# tasks, one merge, an array job of N match tasks, one finish (merge + COLMAP database and
# mapper). Each array task finds its shard in SLURM_ARRAY_TASK_ID (--shard auto).
#
#   N=16 bash examples/cluster/slurm_submit.sh /data/images /scratch/out
#
# Adjust the #SBATCH lines of slurm_task.sbatch (partition, time, CPUs) to your cluster.
set -euo pipefail
images=${1:?IMAGES}; out=${2:?OUT}
N=${N:-8}
here=$(cd "$(dirname "$0")" && pwd)
sub() { sbatch --parsable "$@"; }
j1=$(sub --job-name=dedode-extract --array=0-$((N - 1)) "$here/slurm_task.sbatch" extract "$images" "$out")
j2=$(sub --job-name=dedode-merge --dependency=afterok:"$j1" "$here/slurm_task.sbatch" merge-features "$out")
j3=$(sub --job-name=dedode-match --array=0-$((N - 1)) --dependency=afterok:"$j2" "$here/slurm_task.sbatch" match "$out")
j4=$(sub --job-name=dedode-finish --dependency=afterok:"$j3" "$here/slurm_task.sbatch" finish "$images" "$out")
echo "submitted: extract $j1 (array of $N), merge $j2, match $j3 (array of $N), finish $j4"
