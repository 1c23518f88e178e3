#!/usr/bin/env bash
#SBATCH --job-name=dedode-train
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=4
#SBATCH --gpus-per-node=4
#SBATCH --cpus-per-task=8
#SBATCH --time=24:00:00
#SBATCH --output=dedode-train-%j.log
# Data-parallel training on 2 nodes x 4 GPUs: srun starts one process per task, and each
# reads its rank from the step's environment (SLURM_PROCID, SLURM_STEP_NUM_TASKS,
# SLURM_LOCALID -> cuda:LOCAL_RANK), the rendezvous host from SLURM_STEP_NODELIST (its
# first node) and the port from SLURM_JOB_ID. No --rank / --world-size needed. NCCL runs
# between the GPUs of a CUDA build with -DDEDODE_WITH_NCCL=ON, Gloo otherwise.
#
#   CONFIG=configs/train_detector_L.json OUT=/scratch/run1 sbatch examples/cluster/slurm_train.sbatch
set -euo pipefail
export OMP_NUM_THREADS=${SLURM_CPUS_PER_TASK:-8}
srun bash "${SLURM_SUBMIT_DIR:-.}/examples/cluster/train_step.sh"
