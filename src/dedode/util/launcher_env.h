// What cluster launchers tell a process through its environment, read the way
// torch.distributed's env:// init and the usual Slurm / Kubernetes recipes read it
// (README "On a cluster"):
//   - torchrun (or any env:// launcher): RANK, WORLD_SIZE, MASTER_ADDR, MASTER_PORT, LOCAL_RANK;
//   - Slurm `srun` (a job step: SLURM_STEP_ID set): SLURM_PROCID, SLURM_STEP_NUM_TASKS (else
//     SLURM_NTASKS), SLURM_LOCALID; the rendezvous host is MASTER_ADDR when set, else the first
//     host of SLURM_STEP_NODELIST (else SLURM_JOB_NODELIST); the port MASTER_PORT when set,
//     else 20000 + SLURM_JOB_ID mod 20000 (one port per job, the same on every node);
//   - array jobs, for sharding: Slurm SLURM_ARRAY_TASK_ID with SLURM_ARRAY_TASK_MIN / _MAX /
//     _COUNT; Kubernetes Indexed Jobs JOB_COMPLETION_INDEX with the shard count given once
//     as DEDODE_SHARD_COUNT (the Job's `completions`).
// The readers take the environment as a lookup function, so tests pass a map.
#pragma once

#include <c10/core/Device.h>

#include <functional>
#include <string>

namespace dedode::util {

// name -> value, or nullptr when unset.
using EnvLookup = std::function<const char*(const char*)>;
EnvLookup ProcessEnv();  // std::getenv

struct LauncherRank {
  std::string launcher;     // "torchrun" | "slurm"; "" when no launcher set the rank
  int rank = 0;             // this process, 0 .. world_size - 1
  int world_size = 1;       // processes in the job
  int local_rank = -1;      // this process on its node (-1: not given)
  std::string master_addr;  // rendezvous host (rank 0's)
  int master_port = 0;      // rendezvous TCP port
  bool present() const { return !launcher.empty(); }
};

// The data-parallel rank a launcher set. Throws std::invalid_argument naming the variables
// when the environment is half set (RANK without WORLD_SIZE, RANK and WORLD_SIZE without
// MASTER_ADDR / MASTER_PORT, srun without SLURM_PROCID, ...) or holds a bad value.
LauncherRank ReadLauncherRank(const EnvLookup& env);

struct LauncherShard {
  std::string launcher;  // "slurm-array" | "kubernetes"
  int index = 1;         // this shard, 1 .. count (dedode's --shard k/n)
  int count = 1;
};

// The shard an array job gives this process (for --shard auto). Throws
// std::invalid_argument when no array job is found, or its variables are incomplete or
// inconsistent (an array with a step or gaps, an index outside the count).
LauncherShard ReadLauncherShard(const EnvLookup& env);

// The first host of a Slurm host list: "gpu[03-05,9],cpu1" -> "gpu03", "n1,n2" -> "n1".
// Throws std::invalid_argument on an empty or malformed list.
std::string FirstHostOfNodeList(const std::string& nodelist);

// `device` with the local rank as its CUDA index when it is CUDA without an index
// ("cuda" -> "cuda:LOCAL_RANK"); other devices, or local_rank < 0, come back unchanged.
c10::Device DeviceForLocalRank(const c10::Device& device, int local_rank);

}  // namespace dedode::util
