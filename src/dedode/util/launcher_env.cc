#include "dedode/util/launcher_env.h"

#include <cstdlib>
#include <stdexcept>
#include <vector>

namespace dedode::util {

namespace {

bool Has(const EnvLookup& env, const char* name) {
  const char* v = env(name);
  return v && *v;
}

std::string Text(const EnvLookup& env, const char* name) {
  const char* v = env(name);
  return v ? std::string(v) : std::string();
}

// A whole non-negative decimal integer (no sign, no spaces, at most 9 digits).
int Int(const EnvLookup& env, const char* name, int min_value = 0) {
  const std::string s = Text(env, name);
  bool ok = !s.empty() && s.size() <= 9 && s.find_first_not_of("0123456789") == std::string::npos;
  const int v = ok ? std::stoi(s) : 0;
  if (!ok || v < min_value)
    throw std::invalid_argument("environment: " + std::string(name) + "='" + s + "' is not an integer >= " +
                                std::to_string(min_value));
  return v;
}

std::string Listing(const EnvLookup& env, const std::vector<const char*>& names) {
  std::string s;
  for (const char* n : names) s += std::string(s.empty() ? "" : ", ") + n + "=" + (Has(env, n) ? Text(env, n) : "<unset>");
  return s;
}

void CheckRank(const LauncherRank& r, const std::string& what) {
  if (r.world_size < 1 || r.rank >= r.world_size)
    throw std::invalid_argument("environment (" + what + "): rank " + std::to_string(r.rank) +
                                " is outside world size " + std::to_string(r.world_size));
  if (r.master_port < 1 || r.master_port > 65535)
    throw std::invalid_argument("environment (" + what + "): rendezvous port " + std::to_string(r.master_port) +
                                " is outside 1..65535");
}

}  // namespace

EnvLookup ProcessEnv() {
  return [](const char* name) -> const char* { return std::getenv(name); };
}

std::string FirstHostOfNodeList(const std::string& list) {
  // The first entry ends at a comma outside brackets; a bracket range keeps its first value.
  std::string first;
  int depth = 0;
  for (char c : list) {
    if (c == '[') ++depth;
    if (c == ']') --depth;
    if (depth < 0 || depth > 1) break;
    if (c == ',' && depth == 0) break;
    first += c;
  }
  const size_t open = first.find('[');
  if (list.empty() || first.empty() || depth != 0 || open == 0) {
    throw std::invalid_argument("Slurm node list '" + list + "' is empty or malformed");
  }
  if (open == std::string::npos) return first;
  const size_t close = first.find(']', open);
  if (close == std::string::npos || close == open + 1)
    throw std::invalid_argument("Slurm node list '" + list + "' is empty or malformed");
  const std::string inner = first.substr(open + 1, close - open - 1);
  const std::string lo = inner.substr(0, inner.find_first_of(",-"));
  if (lo.empty() || lo.find_first_not_of("0123456789") != std::string::npos)
    throw std::invalid_argument("Slurm node list '" + list + "' has a malformed range '[" + inner + "]'");
  return first.substr(0, open) + lo + first.substr(close + 1);
}

LauncherRank ReadLauncherRank(const EnvLookup& env) {
  LauncherRank r;
  const std::vector<const char*> torchrun = {"RANK", "WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT"};
  if (Has(env, "RANK") || Has(env, "WORLD_SIZE")) {
    for (const char* n : torchrun)
      if (!Has(env, n))
        throw std::invalid_argument(
            "environment: a launcher set part of torch.distributed's env:// variables (" + Listing(env, torchrun) +
            "); " + n + " is missing. Set all four (torchrun does), unset them, or give --rank / --world-size / "
            "--master-addr / --master-port");
    r.launcher = "torchrun";
    r.rank = Int(env, "RANK");
    r.world_size = Int(env, "WORLD_SIZE", 1);
    r.master_addr = Text(env, "MASTER_ADDR");
    r.master_port = Int(env, "MASTER_PORT", 1);
    if (Has(env, "LOCAL_RANK")) r.local_rank = Int(env, "LOCAL_RANK");
    CheckRank(r, "torchrun");
    return r;
  }
  if (!Has(env, "SLURM_STEP_ID")) return r;  // not an srun step (a batch script or no Slurm)
  const std::vector<const char*> slurm = {"SLURM_PROCID", "SLURM_STEP_NUM_TASKS", "SLURM_NTASKS", "SLURM_LOCALID",
                                          "SLURM_STEP_NODELIST", "SLURM_JOB_NODELIST", "SLURM_JOB_ID"};
  const char* tasks = Has(env, "SLURM_STEP_NUM_TASKS") ? "SLURM_STEP_NUM_TASKS" : "SLURM_NTASKS";
  const char* nodes = Has(env, "SLURM_STEP_NODELIST") ? "SLURM_STEP_NODELIST" : "SLURM_JOB_NODELIST";
  for (const char* n : {"SLURM_PROCID", tasks})
    if (!Has(env, n))
      throw std::invalid_argument("environment: an srun step (SLURM_STEP_ID set) without " + std::string(n) + " (" +
                                  Listing(env, slurm) + ")");
  if (!Has(env, "MASTER_ADDR") && !Has(env, nodes))
    throw std::invalid_argument("environment: an srun step without a node list to find rank 0's host (" +
                                Listing(env, slurm) + "); set MASTER_ADDR");
  if (!Has(env, "MASTER_PORT") && !Has(env, "SLURM_JOB_ID"))
    throw std::invalid_argument("environment: an srun step without SLURM_JOB_ID to derive the port from; set MASTER_PORT");
  r.launcher = "slurm";
  r.rank = Int(env, "SLURM_PROCID");
  r.world_size = Int(env, tasks, 1);
  if (Has(env, "SLURM_LOCALID")) r.local_rank = Int(env, "SLURM_LOCALID");
  r.master_addr = Has(env, "MASTER_ADDR") ? Text(env, "MASTER_ADDR") : FirstHostOfNodeList(Text(env, nodes));
  r.master_port = Has(env, "MASTER_PORT") ? Int(env, "MASTER_PORT", 1) : 20000 + Int(env, "SLURM_JOB_ID") % 20000;
  CheckRank(r, "slurm");
  return r;
}

LauncherShard ReadLauncherShard(const EnvLookup& env) {
  LauncherShard s;
  if (Has(env, "SLURM_ARRAY_TASK_ID")) {
    const std::vector<const char*> vars = {"SLURM_ARRAY_TASK_ID", "SLURM_ARRAY_TASK_MIN", "SLURM_ARRAY_TASK_MAX",
                                           "SLURM_ARRAY_TASK_COUNT"};
    for (const char* n : vars)
      if (!Has(env, n))
        throw std::invalid_argument("--shard auto: a Slurm array task without " + std::string(n) + " (" +
                                    Listing(env, vars) + ")");
    const int id = Int(env, "SLURM_ARRAY_TASK_ID"), lo = Int(env, "SLURM_ARRAY_TASK_MIN");
    const int hi = Int(env, "SLURM_ARRAY_TASK_MAX"), count = Int(env, "SLURM_ARRAY_TASK_COUNT", 1);
    if (hi < lo || hi - lo + 1 != count || id < lo || id > hi)
      throw std::invalid_argument("--shard auto: the Slurm array is not one contiguous range of step 1 (" +
                                  Listing(env, vars) + "); submit --array=0-" + std::to_string(count - 1) +
                                  " or pass --shard k/n");
    s.launcher = "slurm-array";
    s.index = id - lo + 1;
    s.count = count;
    return s;
  }
  if (Has(env, "JOB_COMPLETION_INDEX")) {
    if (!Has(env, "DEDODE_SHARD_COUNT"))
      throw std::invalid_argument(
          "--shard auto: a Kubernetes Indexed Job (JOB_COMPLETION_INDEX=" + Text(env, "JOB_COMPLETION_INDEX") +
          ") needs the shard count once in DEDODE_SHARD_COUNT (the Job's completions)");
    s.launcher = "kubernetes";
    s.count = Int(env, "DEDODE_SHARD_COUNT", 1);
    s.index = Int(env, "JOB_COMPLETION_INDEX") + 1;
    if (s.index > s.count)
      throw std::invalid_argument("--shard auto: JOB_COMPLETION_INDEX=" + Text(env, "JOB_COMPLETION_INDEX") +
                                  " is outside DEDODE_SHARD_COUNT=" + std::to_string(s.count));
    return s;
  }
  throw std::invalid_argument(
      "--shard auto: no array job in the environment (Slurm SLURM_ARRAY_TASK_ID, Kubernetes JOB_COMPLETION_INDEX); "
      "pass --shard k/n");
}

c10::Device DeviceForLocalRank(const c10::Device& device, int local_rank) {
  if (local_rank < 0 || !device.is_cuda() || device.has_index()) return device;
  return c10::Device(c10::kCUDA, static_cast<c10::DeviceIndex>(local_rank));
}

}  // namespace dedode::util
