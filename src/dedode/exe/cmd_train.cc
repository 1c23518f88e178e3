#include <iostream>
#include <memory>

#include "dedode/exe/commands.h"
#include "dedode/train/trainer.h"

namespace dedode::exe {
namespace {

// Flags override the config file; -1 / empty = keep the file's value.
struct TrainFlags {
  std::string config;
  std::string output_dir, device, precision, data_root;
  int threads = -1;
  int64_t steps = -1;
  bool no_resume = false;
  train::DistributedOptions dist;
  bool dist_given = false;
};

int RunTrain(const TrainFlags& f) {
  train::TrainerOptions o = f.config.empty() ? train::TrainerOptions() : train::ReadTrainerConfig(f.config);
  if (!f.output_dir.empty()) o.output_dir = f.output_dir;
  if (!f.device.empty()) o.device = f.device;
  if (!f.precision.empty()) o.precision = f.precision;
  if (!f.data_root.empty()) o.data.data_root = f.data_root;
  if (f.threads >= 0) o.threads = f.threads;
  if (f.steps >= 0) o.stop_after_steps = f.steps;
  if (f.no_resume) o.resume = false;
  if (f.dist_given) o.dist = f.dist;
  if (o.data.data_root.empty()) throw std::invalid_argument("no training data: set data.data_root in the config or --data-root");
  const train::TrainResult r = train::TrainDetector(o);
  if (o.dist.rank == 0) {
    std::cout << "trained steps " << r.first_step << " .. " << r.last_step << " of " << o.TotalSteps();
    if (!r.losses.empty()) std::cout << ", last loss " << r.losses.back();
    std::cout << "\n";
    for (const auto& [step, v] : r.evaluations) std::cout << "held-out percent inliers at step " << step << ": " << v << "\n";
    if (!r.exported.empty()) std::cout << "exported " << r.exported << "\n";
  }
  return 0;
}

}  // namespace

void RegisterTrain(CLI::App& app, Action* run) {
  auto f = std::make_shared<TrainFlags>();
  auto* sub = app.add_subcommand("train", "Train a model (DeDoDe v2 detector recipe)");
  auto* det = sub->add_subcommand("detector", "Train the keypoint detector (KeyPointLoss, MegaDepth-layout data)");
  sub->require_subcommand(1);
  const train::TrainerOptions d;
  det->add_option("--config", f->config,
                  "JSON config: keys = TrainerOptions fields (preset, num_pairs, batch_size, encoder_lr, ...) with "
                  "nested \"loss\", \"data\", \"eval_data\", \"dist\" (see docs/TRAINING.md)");
  det->add_option("--data-root", f->data_root, "Overrides data.data_root (MegaDepth layout)");
  det->add_option("--output", f->output_dir, "Overrides output_dir (default " + d.output_dir + ")");
  det->add_option("--device", f->device, "Overrides device: cpu or cuda (default " + d.device + ")");
  det->add_option("--precision", f->precision, "Overrides precision: fp32, or fp16 / bf16 autocast on CUDA (default " + d.precision + ")");
  det->add_option("--threads", f->threads, "Overrides threads (0 = all cores)");
  det->add_option("--steps", f->steps, "Stop this run after N steps (the schedule still spans num_pairs)");
  det->add_flag("--no-resume", f->no_resume, "Start fresh even if a checkpoint exists");
  det->add_option("--rank", f->dist.rank, "Data-parallel rank (with --world-size)")->capture_default_str();
  det->add_option("--world-size", f->dist.world_size, "Number of data-parallel processes")->capture_default_str();
  det->add_option("--master-addr", f->dist.master_addr, "Address of rank 0 (rendezvous)")->capture_default_str();
  det->add_option("--master-port", f->dist.master_port, "TCP port of the rendezvous")->capture_default_str();
  det->add_option("--backend", f->dist.backend, "auto, gloo or nccl")->capture_default_str();
  det->callback([run, f, det] {
    f->dist_given = det->count("--rank") || det->count("--world-size") || det->count("--master-addr") ||
                    det->count("--master-port") || det->count("--backend");
    *run = [f] { return RunTrain(*f); };
  });
}

}  // namespace dedode::exe
