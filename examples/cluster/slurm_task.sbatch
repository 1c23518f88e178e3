#!/usr/bin/env bash
#SBATCH --cpus-per-task=8
#SBATCH --mem=16G
#SBATCH --time=04:00:00
#SBATCH --output=dedode-%x-%A_%a.log
# One step of the pipeline (slurm_submit.sh submits it, as an array job for the sharded
# steps). Slurm runs a copy of this script, so the step script is found through the
# submission directory.
set -euo pipefail
export OMP_NUM_THREADS=${SLURM_CPUS_PER_TASK:-8}
exec bash "${SLURM_SUBMIT_DIR:-.}/examples/cluster/pipeline_step.sh" "$@"
