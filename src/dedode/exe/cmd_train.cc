#include <iostream>
#include <memory>

#include "dedode/exe/commands.h"
#include "dedode/exe/common.h"
#include "dedode/train/trainer.h"
#include "dedode/util/device.h"
#include "dedode/util/interrupt.h"
#include "dedode/util/launcher_env.h"

namespace dedode::exe {
namespace {

// Flags override the config file; -1 / empty = keep the file's value.
struct TrainFlags {
  std::string config;
  std::string output_dir, device, precision, data_root, photos_dir, detector;
  int threads = -1;
  int64_t steps = -1;
  bool no_resume = false;
  bool gradient_checkpointing = false;  // --gradient-checkpointing
  bool print_config = false;
  train::DistributedOptions dist;
  // Which of --rank / --world-size / --master-addr / --master-port / --backend were given:
  // each wins over the config file and the launcher's environment.
  bool rank_given = false, world_given = false, addr_given = false, port_given = false, backend_given = false;
};

// The data-parallel setup: the config file's, then what a launcher set in the environment
// (torchrun, srun; util/launcher_env.h), then each flag given. Under a launcher, LOCAL_RANK
// picks cuda:LOCAL_RANK for a CUDA device without an index.
void ApplyDistributed(const TrainFlags& f, train::TrainerOptions& o) {
  const util::LauncherRank env = util::ReadLauncherRank(util::ProcessEnv());
  if (env.present()) {
    o.dist.rank = env.rank;
    o.dist.world_size = env.world_size;
    o.dist.master_addr = env.master_addr;
    o.dist.master_port = env.master_port;
    o.device = util::DeviceForLocalRank(o.device, env.local_rank);
  }
  if (f.rank_given) o.dist.rank = f.dist.rank;
  if (f.world_given) o.dist.world_size = f.dist.world_size;
  if (f.addr_given) o.dist.master_addr = f.dist.master_addr;
  if (f.port_given) o.dist.master_port = f.dist.master_port;
  if (f.backend_given) o.dist.backend = f.dist.backend;
  if (env.present())
    std::cerr << "train: rank " << o.dist.rank << " of " << o.dist.world_size << " (local rank " << env.local_rank
              << ") from the " << env.launcher << " environment, rendezvous " << o.dist.master_addr << ":"
              << o.dist.master_port << ", device " << util::DeviceName(o.device) << "\n";
}

int RunTrain(const TrainFlags& f, const train::TrainerOptions& defaults) {
  train::TrainerOptions o = f.config.empty() ? defaults : train::ReadTrainerConfig(f.config, defaults);
  if (!f.output_dir.empty()) o.output_dir = f.output_dir;
  if (!f.device.empty()) o.device = util::ParseDevice(f.device);
  if (!f.precision.empty()) o.precision = models::ParsePrecision(f.precision);
  if (!f.data_root.empty()) o.data.data_root = f.data_root;
  if (!f.photos_dir.empty()) o.homography.photos_dir = f.photos_dir;
  if (!f.detector.empty()) {
    if (f.detector == "auto")
      throw std::invalid_argument("--detector auto: name the frozen detector (a file, L, L-v1 or S)");
    const std::string file = models::ModelFileForAlias(f.detector, models::NetworkKind::kDetector);  // L / L-v1 / S
    (o.task == train::TrainTask::kLightGlue ? o.lightglue.detector : o.descriptor.detector) = file;
  }
  if (f.threads >= 0) o.threads = f.threads;
  if (f.steps >= 0) o.stop_after_steps = f.steps;
  if (f.no_resume) o.resume = false;
  if (f.gradient_checkpointing) o.gradient_checkpointing = true;
  ApplyDistributed(f, o);
  if (f.print_config) {
    std::cout << train::TrainerConfigJson(o) << "\n";
    return 0;
  }
  util::StopSignals stop("train");
  const train::TrainResult r = train::Train(o);
  if (r.stopped) {
    std::cerr << "train: stopped by " << util::StopSignalName() << " after step " << r.last_step << " of "
              << o.TotalSteps() << "; checkpoint saved in " << o.output_dir
              << "/checkpoints; run the same command again to resume from step " << r.last_step << "\n";
    return util::StopExitCode();
  }
  if (o.dist.rank == 0) {
    std::cout << "trained steps " << r.first_step << " .. " << r.last_step << " of " << o.TotalSteps();
    if (!r.losses.empty()) std::cout << ", last loss " << r.losses.back();
    std::cout << "\n";
    const char* metric = o.task == train::TrainTask::kDetector     ? "held-out percent inliers"
                         : o.task == train::TrainTask::kDescriptor ? "held-out mutual-NN precision"
                                                                   : "held-out match precision";
    for (const auto& [step, v] : r.evaluations) std::cout << metric << " at step " << step << ": " << v << "\n";
    for (const auto& [step, v] : r.eval_nll) std::cout << "held-out NLL at step " << step << ": " << v << "\n";
    if (o.task == train::TrainTask::kDescriptor)
      std::cout << "steps without a ground-truth pair (skipped): " << r.empty_steps << "\n";
    if (!r.exported.empty()) std::cout << "exported " << r.exported << "\n";
  }
  return 0;
}

CLI::App* AddTrainSubcommand(CLI::App* parent, const char* name, const char* what, const train::TrainerOptions& d,
                             Action* run) {
  auto f = std::make_shared<TrainFlags>();
  auto* sub = parent->add_subcommand(name, what);
  sub->add_option("--config", f->config,
                  "JSON config over the defaults below: keys = TrainerOptions fields with nested objects "
                  "(see docs/TRAINING.md); unknown keys are errors");
  sub->add_option("--data-root", f->data_root,
                  "Overrides data.data_root (MegaDepth layout, e.g. `dedode synth` output)");
  sub->add_option("--photos", f->photos_dir, "Overrides homography.photos_dir (homography pairs from a photo folder)");
  if (d.task == train::TrainTask::kDescriptor)
    sub->add_option("--detector", f->detector,
                    "Overrides descriptor.detector: the frozen detector (a .pth, or L / L-v1 / S)");
  sub->add_option("--output", f->output_dir, "Overrides output_dir (default " + d.output_dir + ")");
  sub->add_option("--device", f->device,
                  "Overrides device: cpu, cuda or cuda:N (default " + util::DeviceName(d.device) + ")");
  sub->add_option("--precision", f->precision,
                  "Overrides precision: fp32, or fp16 / bf16 autocast on CUDA (default " +
                      std::string(models::PrecisionName(d.precision)) + ")");
  sub->add_option("--threads", f->threads, "Overrides threads (0 = all cores)");
  sub->add_option("--steps", f->steps, "Stop this run after N steps (the schedule still spans num_pairs)");
  sub->add_flag("--no-resume", f->no_resume, "Start fresh even if a checkpoint exists");
  sub->add_flag("--gradient-checkpointing", f->gradient_checkpointing,
                "Sets gradient_checkpointing: rerun the networks' segments in the backward pass (same gradients, "
                "~2.2x less memory, ~30-50% more time)");
  sub->add_flag("--print-config", f->print_config, "Print the resolved configuration (every key) as JSON and exit");
  sub->add_option("--rank", f->dist.rank,
                  "Data-parallel rank (with --world-size); default: RANK (torchrun) or SLURM_PROCID (srun), else 0")
      ->capture_default_str();
  sub->add_option("--world-size", f->dist.world_size,
                  "Number of data-parallel processes; default: WORLD_SIZE or SLURM_STEP_NUM_TASKS, else 1")
      ->capture_default_str();
  sub->add_option("--master-addr", f->dist.master_addr,
                  "Address of rank 0 (rendezvous); default: MASTER_ADDR, else the first host of the Slurm node list")
      ->capture_default_str();
  sub->add_option("--master-port", f->dist.master_port,
                  "TCP port of the rendezvous; default: MASTER_PORT, else 20000 + SLURM_JOB_ID mod 20000 under srun")
      ->capture_default_str();
  sub->add_option("--backend", f->dist.backend, "auto, gloo or nccl")->capture_default_str();
  sub->footer("Config keys and their defaults (--config FILE overrides any of them):\n" + train::TrainerConfigJson(d));
  sub->callback([run, f, sub, d] {
    f->rank_given = sub->count("--rank") > 0;
    f->world_given = sub->count("--world-size") > 0;
    f->addr_given = sub->count("--master-addr") > 0;
    f->port_given = sub->count("--master-port") > 0;
    f->backend_given = sub->count("--backend") > 0;
    *run = [f, d] { return RunTrain(*f, d); };
  });
  return sub;
}

}  // namespace

void RegisterTrain(CLI::App& app, Action* run) {
  auto* sub = app.add_subcommand("train", "Train a model (DeDoDe v2 detector recipe, DeDoDe v1 descriptor recipe)");
  sub->require_subcommand(1);
  AddTrainSubcommand(sub, "detector",
                     "Train the keypoint detector (KeyPointLoss; MegaDepth-layout scenes and/or homography pairs)",
                     train::TrainerOptions::Detector(), run);
  AddTrainSubcommand(sub, "descriptor",
                     "Train a descriptor against a frozen detector (DescriptorLoss; MegaDepth-layout scenes and/or "
                     "homography pairs)",
                     train::TrainerOptions::Descriptor(), run);
  AddTrainSubcommand(sub, "lightglue",
                     "Train LightGlue over a frozen detector + descriptor (glue-factory's loss; homography pairs "
                     "and/or MegaDepth-layout scenes)",
                     train::TrainerOptions::LightGlue(), run);
}

}  // namespace dedode::exe
