#!/usr/bin/env bash
# One data-parallel training process (slurm_train.sbatch runs one per srun task; torchrun
# --nnodes 2 --nproc-per-node 4 --no-python bash examples/cluster/train_step.sh works the
# same way): `dedode train` reads RANK / WORLD_SIZE / MASTER_ADDR / MASTER_PORT / LOCAL_RANK
# (torchrun) or the srun step's SLURM_* variables itself. Resumable: a requeued job continues
# from the last checkpoint in $OUT.
#   $CONFIG: training config (configs/*.json); $OUT: output folder; $TASK: detector |
#   descriptor | lightglue (default detector); $DEVICE: cuda (the local rank picks the GPU) or cpu.
set -euo pipefail
DEDODE=${DEDODE:-dedode}
"$DEDODE" train "${TASK:-detector}" --config "${CONFIG:?CONFIG}" --output "${OUT:?OUT}" --device "${DEVICE:-cuda}" \
  ${DEDODE_TRAIN_FLAGS:-}
