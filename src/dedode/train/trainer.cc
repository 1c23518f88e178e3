#include "dedode/train/trainer.h"

#include <ATen/ATen.h>
#include <ATen/autocast_mode.h>
#include <nlohmann/json.hpp>
#include <torch/nn/modules/batchnorm.h>
#include <torch/nn/utils/clip_grad.h>
#include <torch/optim/adamw.h>
#include <torch/version.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <iostream>
#include <memory>
#include <stdexcept>

#include "dedode/feature/describe.h"
#include "dedode/feature/keypoints.h"
#include "dedode/feature/steerer.h"
#include "dedode/io/checkpoint.h"
#include "dedode/models/cuda_autocast.h"
#include "dedode/models/grad_checkpoint.h"
#include "dedode/models/descriptor.h"
#include "dedode/models/detector.h"
#include "dedode/models/presets.h"
#include "dedode/models/state_dict.h"
#include "dedode/train/gt_warp.h"
#include "dedode/train/trainer_tasks.h"
#include "dedode/train/training_state.h"
#include "dedode/util/atomic_file.h"
#include "dedode/util/device.h"
#include "dedode/util/interrupt.h"
#include "dedode/util/progress.h"
#include "dedode/util/process_stats.h"
#include "dedode/models/weights.h"

namespace dedode::train {
namespace fs = std::filesystem;

namespace {

// torchvision vgg19_bn "features.<i>.*" (i < 40) into the detector's "encoder.layers.<i>.*",
// strictly: every encoder tensor must come from the file with the same shape.
void LoadVggEncoder(torch::nn::Module& model, const std::string& path) {
  const io::StateDict vgg = io::LoadStateDict(path);
  io::StateDict merged = models::ModuleStateDict(model);
  merged.source = path;
  for (auto& [key, tensor] : merged.entries) {
    if (key.rfind("encoder.layers.", 0) != 0) continue;
    const std::string src = "features." + key.substr(std::string("encoder.layers.").size());
    const at::Tensor* t = vgg.Find(src);
    if (!t)
      throw std::runtime_error(path + ": missing '" + src + "' (expected torchvision's vgg19_bn state_dict, found " +
                               models::GuessCheckpointKind(vgg) + ")");
    if (t->sizes() != tensor.sizes())
      throw std::runtime_error(path + ": '" + src + "' has shape " + models::ShapeString(t->sizes()) +
                               ", the encoder needs " + models::ShapeString(tensor.sizes()));
    tensor = *t;
  }
  models::LoadStateDictStrict(model, merged, "encoder initialisation");
}

struct Checkpoint {
  fs::path dir;
  int64_t next_step = 0;
  double loss_scale = 65536;
  int64_t good_steps = 0;
  int64_t empty_steps = 0;
};

json OptionsFingerprint(const TrainerOptions& o) {
  json j = {{"preset", o.preset},
            {"num_pairs", o.num_pairs},
            {"batch_size", o.batch_size},
            {"seed", o.seed},
            {"sample_chunk_steps", o.sample_chunk_steps}};
  if (o.task != TrainTask::kDetector) {
    j["task"] = TrainTaskName(o.task);
    j["detector"] = o.descriptor.detector;
    j["num_keypoints"] = o.descriptor.num_keypoints;
    if (o.descriptor.steerer != "none") j["steerer"] = o.descriptor.steerer;
  }
  if (!o.arch.encoder_widths.empty() || o.arch.hidden_blocks >= 0 || o.arch.dim >= 0)
    j["arch"] = {
        {"encoder_widths", o.arch.encoder_widths}, {"hidden_blocks", o.arch.hidden_blocks}, {"dim", o.arch.dim}};
  if (o.HomographyFraction() > 0) j["homography_fraction"] = o.HomographyFraction();
  return j;
}

void WriteJsonLine(const fs::path& path, const json& j) {
  std::ofstream f(path, std::ios::app);
  errno = 0;
  f << j.dump() << "\n";
  f.flush();
  if (!f) throw std::runtime_error(path.string() + ": " + util::WriteErrorText(errno ? errno : EIO));
}

// Drops a trailing partial line (a kill during a write) so that appending goes on cleanly.
void TruncatePartialLine(const fs::path& path) {
  if (!fs::exists(path)) return;
  const std::string text = [&] {
    std::ifstream f(path, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(f), {});
  }();
  if (text.empty() || text.back() == '\n') return;
  const size_t keep = text.rfind('\n') == std::string::npos ? 0 : text.rfind('\n') + 1;
  fs::resize_file(path, keep);
}

// One source's sampling chunks (cached): the items of step s are
// chunk(s / chunk_steps)[(s % chunk_steps) * batch ...].
class ChunkedItems {
 public:
  ChunkedItems(const PairSource* src, const TrainerOptions& o, uint64_t salt) : src_(src), o_(o), salt_(salt) {}
  std::vector<int64_t> ForStep(int64_t step) {
    const int64_t c = step / o_.sample_chunk_steps;
    if (c != chunk_id_) {
      chunk_id_ = c;
      items_.clear();
      const int64_t need = o_.sample_chunk_steps * o_.batch_size;
      for (uint64_t round = 0; int64_t(items_.size()) < need; ++round) {
        const auto draw =
            src_->SampleItems(need - int64_t(items_.size()), Mix(Mix(o_.seed ^ salt_, uint64_t(c)), round));
        items_.insert(items_.end(), draw.begin(), draw.end());
      }
    }
    const int64_t off = (step % o_.sample_chunk_steps) * o_.batch_size;
    return std::vector<int64_t>(items_.begin() + off, items_.begin() + off + o_.batch_size);
  }

 private:
  const PairSource* src_;
  const TrainerOptions& o_;
  uint64_t salt_;
  int64_t chunk_id_ = -1;
  std::vector<int64_t> items_;
};

// One training run as named steps (data, model, optimiser, resume, then per step: schedule,
// batch, forward/backward, update, log, checkpoint, evaluate), the same for both tasks;
// RunTraining is the loop over them.
class TrainingRun {
 public:
  explicit TrainingRun(const TrainerOptions& o)
      : o_(o),
        device_(o.device),
        pg_(o.dist, device_),
        lead_(pg_.rank() == 0),
        world_(pg_.world_size()),
        descriptor_task_(o.task != TrainTask::kDetector),
        hfrac_(o.HomographyFraction()),
        out_(o.output_dir),
        ckpt_root_(out_ / "checkpoints"),
        metrics_(out_ / "metrics.jsonl"),
        primary_(o.task == TrainTask::kDescriptor  ? "eval_mnn_precision"
                 : o.task == TrainTask::kLightGlue ? "eval_match_precision"
                                                   : "eval_percent_inliers") {
    BuildData();
    BuildModel();
    BuildOptimizer();
    Resume();
  }

  TrainResult Run() {
    if (ck_.next_step == 0 && lead_) {
      std::ofstream(metrics_, std::ios::trunc).flush();
      Evaluate(0);
    }
    const int64_t total = o_.TotalSteps();
    ChunkedItems mega_items(mega_.get(), o_, 0), homog_items(homog_.get(), o_, 0x40E06);
    t_run_ = t_log_ = util::Clock::now();
    int64_t step = ck_.next_step;
    for (; step < total; ++step) {
      if (o_.stop_after_steps >= 0 && step - ck_.next_step >= o_.stop_after_steps) break;
      const double factor = SetLearningRates(step, total);
      const bool use_homog = StepUsesHomography(step);
      const PairBatch batch = StepBatch(step, use_homog, use_homog ? homog_items : mega_items);
      const bool log_now = (step + 1) % o_.log_every == 0 || step + 1 == total;
      StepOutcome r = TrainStep(batch, log_now);
      Log(step, total, factor, use_homog, r, log_now);
      if (o_.checkpoint_every > 0 && (step + 1) % o_.checkpoint_every == 0 && step + 1 < total)
        SaveCheckpoint(step + 1);
      if (o_.eval_every > 0 && (step + 1) % o_.eval_every == 0 && step + 1 < total) Evaluate(step + 1);
      if (StopAgreed()) {  // a stop signal on any rank: every rank stops after this same step
        res_.stopped = true;
        ++step;
        break;
      }
    }
    res_.last_step = step;
    if (step != res_.first_step) SaveCheckpoint(step);
    if (step == total) {
      Evaluate(step);
      Export();
    }
    pg_.Barrier();
    return res_;
  }

 private:
  struct StepOutcome {
    json line;             // the metrics line so far ({"step": ..., task metrics})
    double loss = 0;       // the step's loss over all ranks
    double grad_norm = 0;  // before clipping
    bool empty = false;    // no ground-truth pair on any rank: skipped
  };

  // Data: MegaDepth-layout scenes and/or homography pairs; the held-out set is the
  // MegaDepth one unless the run trains on homography pairs only.
  void BuildData() {
    if (hfrac_ < 1) mega_ = std::make_unique<MegaDepthDataset>(o_.data);
    if (hfrac_ > 0) homog_ = std::make_unique<HomographyDataset>(o_.homography);
    if (o_.eval_pairs <= 0 || !lead_) return;
    if (mega_) {
      MegaDepthDatasetOptions eo = o_.eval_data;
      if (eo.data_root.empty()) {
        eo = o_.data;
        eo.split = "test";
        eo.augment.rotate = eo.augment.flip = false;
        eo.min_overlaps = {o_.data.min_overlaps.front()};
      }
      eval_set_ = std::make_unique<MegaDepthDataset>(eo);
    } else {
      HomographyDatasetOptions eo = o_.eval_homography;
      if (eo.photos_dir.empty()) {
        eo = o_.homography;
        eo.split = "test";
        eo.augment.rotate = eo.augment.flip = false;
      }
      eo.prior_detections = false;  // the evaluation does not use them
      eval_set_ = std::make_unique<HomographyDataset>(eo);
    }
  }

  // Model: same seed on every rank, then rank 0's weights broadcast.
  void BuildModel() {
    torch::manual_seed(o_.seed);
    task_ = MakeTask(o_, device_);
    torch::nn::Module& model = task_->module();
    const int checkpointed = models::SetGradientCheckpointing(model, o_.gradient_checkpointing);
    if (o_.gradient_checkpointing && pg_.rank() == 0)
      std::cerr << "gradient checkpointing on: " << checkpointed << " encoders / refiners rerun in the backward pass\n";
    if (!o_.vgg19_bn_weights.empty()) LoadVggEncoder(model, models::ResolveWeights(o_.vgg19_bn_weights));
    if (!o_.init_weights.empty())
      models::LoadStateDictStrict(model, io::LoadStateDict(models::ResolveWeights(o_.init_weights)),
                                  std::string("the ") + TrainTaskName(o_.task) + " being trained");
    model.to(device_);
    std::vector<at::Tensor> all;
    for (auto& p : model.parameters()) all.push_back(p.data());
    for (auto& b : model.buffers()) all.push_back(b);
    pg_.Broadcast(all);
    params_ = model.parameters();
  }

  // AdamW with the encoder and decoder groups (official learning rates and weight decay).
  void BuildOptimizer() {
    std::vector<torch::optim::OptimizerParamGroup> groups;
    groups.emplace_back(task_->encoder_params(),
                        std::make_unique<torch::optim::AdamWOptions>(
                            torch::optim::AdamWOptions(o_.encoder_lr).weight_decay(o_.weight_decay)));
    groups.emplace_back(task_->decoder_params(),
                        std::make_unique<torch::optim::AdamWOptions>(
                            torch::optim::AdamWOptions(o_.decoder_lr).weight_decay(o_.weight_decay)));
    optim_ = std::make_unique<torch::optim::AdamW>(
        std::move(groups), torch::optim::AdamWOptions(o_.decoder_lr).weight_decay(o_.weight_decay));
  }

  void Resume() {
    if (lead_) fs::create_directories(ckpt_root_);
    pg_.Barrier();
    const fs::path latest = ckpt_root_ / "latest";
    if (o_.resume && fs::exists(latest)) {
      std::ifstream lf(latest);
      std::string name;
      lf >> name;
      ck_.dir = ckpt_root_ / name;
      json st = json::parse(std::ifstream(ck_.dir / "state.json"));
      if (st.at("options") != OptionsFingerprint(o_))
        throw std::runtime_error((ck_.dir / "state.json").string() + ": the checkpoint was made with options " +
                                 st.at("options").dump() + ", this run has " + OptionsFingerprint(o_).dump() +
                                 " (use another output_dir or resume = false)");
      if (!fs::exists(ck_.dir / "model.pth") && fs::exists(ck_.dir / "model.pt"))
        throw std::runtime_error(
            ck_.dir.string() +
            ": a checkpoint of an older dedode (TorchScript model.pt / optimizer.pt, which are not "
            "loaded: a resume file is read through the restricted loader); start a new output_dir");
      LoadModuleState(task_->module(), (ck_.dir / "model.pth").string());
      LoadAdamWState(*optim_, (ck_.dir / "optimizer.pth").string());
      TruncatePartialLine(metrics_);
      ck_.next_step = st.at("next_step").get<int64_t>();
      ck_.loss_scale = st.value("loss_scale", 65536.0);
      ck_.good_steps = st.value("good_steps", int64_t(0));
      ck_.empty_steps = st.value("empty_steps", int64_t(0));
      if (lead_) std::cerr << "resuming from " << ck_.dir.string() << " at step " << ck_.next_step << "\n";
    }
    res_.first_step = ck_.next_step;
    res_.empty_steps = ck_.empty_steps;
  }

  // CosineAnnealingLR(T_max = total) on both groups; returns the factor.
  double SetLearningRates(int64_t step, int64_t total) {
    const double factor = 0.5 * (1 + std::cos(M_PI * double(step) / double(total)));
    const double base[2] = {o_.encoder_lr, o_.decoder_lr};
    for (size_t g = 0; g < 2; ++g)
      static_cast<torch::optim::AdamWOptions&>(optim_->param_groups()[g].options()).lr(base[g] * factor);
    return factor;
  }

  // The step's source: a draw from (seed, step) against homography_fraction.
  bool StepUsesHomography(int64_t step) const {
    if (hfrac_ >= 1) return true;
    if (hfrac_ <= 0) return false;
    return double(Mix(Mix(o_.seed, uint64_t(step)), 0x50C) >> 11) * 0x1.0p-53 < hfrac_;
  }

  // This rank's share of the step's pairs, on the device.
  PairBatch StepBatch(int64_t step, bool use_homog, ChunkedItems& chunks) {
    const PairSource& src = use_homog ? static_cast<const PairSource&>(*homog_) : *mega_;
    const std::vector<int64_t> items = chunks.ForStep(step);
    const int per_rank = o_.batch_size / world_;
    std::vector<PairBatch> parts;
    for (int s = pg_.rank() * per_rank; s < (pg_.rank() + 1) * per_rank; ++s)
      parts.push_back(src.Get(items[size_t(s)], Mix(Mix(o_.seed, uint64_t(step)), uint64_t(s) + 1)));
    PairBatch b = PairBatch::Cat(parts).To(device_);
    task_->Augment(b, Mix(Mix(o_.seed, uint64_t(step)), 0x57EE2 + uint64_t(pg_.rank())));
    return b;
  }

  // Forward (autocast on CUDA when asked), loss, backward, gradient all-reduce and clipping,
  // optimiser step (skipped for empty steps and, under fp16 loss scaling, non-finite ones).
  StepOutcome TrainStep(const PairBatch& batch, bool log_now) {
    const bool autocast = device_.is_cuda() && o_.precision != models::Precision::kFloat32;
    const bool scale_loss = device_.is_cuda() && o_.precision == models::Precision::kFloat16;
    torch::nn::Module& model = task_->module();
    model.train();
    if (!o_.batchnorm_train)
      for (auto& m : model.modules(false))
        if (dynamic_cast<torch::nn::BatchNorm2dImpl*>(m.get())) m->eval();
    optim_->zero_grad();
    at::Tensor out_t;
    if (autocast) models::SetCudaAutocast(true, models::PrecisionDtype(o_.precision));
    out_t = task_->Forward(at::cat({batch.im_A, batch.im_B}));
    if (autocast) {
      models::SetCudaAutocast(false, at::kFloat);
      at::autocast::clear_cache();
    }
    StepResult r = task_->Loss(out_t, batch, log_now, world_);
    StepOutcome s;
    // Descriptor: a step without any ground-truth pair on any rank is skipped (counted).
    if (r.pair_count.defined()) {
      r.local_pairs = r.pair_count.item<double>();
      pg_.AllReduceSum({r.pair_count});
      s.empty = r.pair_count.item<double>() == 0;
    }
    at::Tensor objective = r.objective;
    // Descriptor: the official loss is one mean over all pairs of the batch; each rank's
    // mean is weighted by its share of the pairs so the averaged gradient equals it.
    if (r.pair_count.defined() && world_ > 1 && !s.empty)
      objective = objective * (double(world_) * r.local_pairs / r.pair_count.item<double>());
    if (scale_loss) objective = objective * ck_.loss_scale;
    objective.backward();
    std::vector<at::Tensor> grads;
    for (auto& p : params_)
      if (p.grad().defined()) grads.push_back(p.mutable_grad());
    pg_.AllReduceMean(grads);
    bool finite = true;
    if (scale_loss) {
      for (auto& g : grads) g.div_(ck_.loss_scale);
      at::Tensor bad = at::zeros({1}, at::TensorOptions().device(device_));
      for (auto& g : grads) bad += (~at::isfinite(g)).sum();
      finite = bad.item<int64_t>() == 0;
    }
    s.grad_norm = torch::nn::utils::clip_grad_norm_(params_, o_.grad_clip);
    if (s.empty) {
      ++res_.empty_steps;
    } else if (finite) {
      optim_->step();
      if (scale_loss && ++ck_.good_steps % 2000 == 0) ck_.loss_scale *= 2;
    } else {
      ck_.loss_scale /= 2;  // skip the step, as torch.cuda.amp.GradScaler
      ck_.good_steps = 0;
    }
    // The task's metrics summed over the ranks.
    std::vector<std::string> names;
    std::vector<double> values;
    for (auto it = r.metrics.begin(); it != r.metrics.end(); ++it) {
      names.push_back(it.key());
      values.push_back(it.value().get<double>());
    }
    at::Tensor vals = at::tensor(values, at::kDouble);
    pg_.AllReduceSum({vals});
    std::map<std::string, double> sums;
    for (size_t k = 0; k < names.size(); ++k) sums[names[k]] = vals[int64_t(k)].item<double>();
    s.line = {{"step", 0}};
    task_->Summarise(sums, world_, &s.line, &s.loss);
    return s;
  }

  // The metrics line (every log_every steps) and the progress bar.
  void Log(int64_t step, int64_t total, double factor, bool use_homog, StepOutcome& r, bool log_now) {
    res_.losses.push_back(r.loss);
    pairs_since_log_ += o_.batch_size;
    if (!r.empty && !std::isfinite(r.loss))
      throw std::runtime_error("trainer: loss became " + std::to_string(r.loss) + " at step " + std::to_string(step));
    if (!log_now || !lead_) return;
    const double dt = util::MsSince(t_log_) / 1000;
    const double pps = dt > 0 ? double(pairs_since_log_) / dt : 0;
    json& line = r.line;
    line["step"] = step + 1;
    line["loss"] = Finite(r.loss);
    line["lr_encoder"] = o_.encoder_lr * factor;
    line["lr_decoder"] = o_.decoder_lr * factor;
    line["grad_norm"] = r.grad_norm;
    line["pairs_per_s"] = pps;
    line["elapsed_s"] = util::MsSince(t_run_) / 1000;
    line["world_size"] = world_;
    line["source"] = use_homog ? "homography" : "megadepth";
    if (descriptor_task_) line["empty_steps"] = res_.empty_steps;
    WriteJsonLine(metrics_, line);
    if (o_.progress) {
      char extra[64];
      std::snprintf(extra, sizeof extra, "  %.2f pairs/s", pps);
      std::cerr << "\r"
                << util::ProgressLine(step + 1 - ck_.next_step, total - ck_.next_step, util::MsSince(t_run_) / 1000,
                                      "step " + std::to_string(step + 1) + "  " + task_->ProgressText(line) + extra)
                << std::flush;
    }
    t_log_ = util::Clock::now();
    pairs_since_log_ = 0;
  }

  // checkpoints/step_N (model, optimiser, state.json) written to a temporary folder and
  // renamed; then checkpoints/latest points at it.
  // util::StopRequested() on any rank (one all-reduce of a flag per step, so the ranks
  // leave the loop together and no collective is left waiting).
  bool StopAgreed() {
    at::Tensor flag = at::tensor({util::StopRequested() ? 1.0 : 0.0}, at::kDouble);
    pg_.AllReduceSum({flag});
    return flag.item<double>() > 0;
  }

  void SaveCheckpoint(int64_t next_step) {
    if (!lead_) return;
    char name[32];
    std::snprintf(name, sizeof name, "step_%08lld", static_cast<long long>(next_step));
    const fs::path dir = ckpt_root_ / name, tmp = ckpt_root_ / (std::string(name) + ".tmp");
    fs::remove_all(tmp);
    try {
      fs::create_directories(tmp);
      SaveModuleState(task_->module(), (tmp / "model.pth").string());
      SaveAdamWState(*optim_, (tmp / "optimizer.pth").string());
      json st = {{"next_step", next_step},
                 {"options", OptionsFingerprint(o_)},
                 {"loss_scale", ck_.loss_scale},
                 {"good_steps", ck_.good_steps},
                 {"empty_steps", res_.empty_steps}};
      util::WriteFileAtomically((tmp / "state.json").string(), st.dump(2) + "\n");
    } catch (const std::exception& e) {  // a full disk: no half checkpoint; "latest" still names the last good one
      std::error_code ec;
      fs::remove_all(tmp, ec);
      throw std::runtime_error("checkpoint at step " + std::to_string(next_step) + " not saved: " + e.what() +
                               "; the previous checkpoint (" + ckpt_root_.string() +
                               "/latest) is unchanged and a rerun resumes from it");
    }
    fs::remove_all(dir);
    fs::rename(tmp, dir);
    util::WriteFileAtomically((ckpt_root_ / "latest").string(), std::string(name) + "\n");
  }

  // The held-out metrics (rank 0), one metrics line.
  void Evaluate(int64_t step) {
    if (!eval_set_) return;
    at::NoGradGuard no_grad;
    task_->module().eval();
    const std::vector<int64_t> items = eval_set_->SampleItems(o_.eval_pairs, Mix(o_.seed, 0xE7A1));
    EvalSums acc;
    for (size_t k = 0; k < items.size(); ++k)
      task_->EvalPair(eval_set_->Get(items[k], Mix(o_.seed ^ 0xE7A1, k)).To(device_), &acc);
    // eval_pairs: pairs with a finite primary metric (as before for the detector).
    json line = {{"step", step},
                 {"eval_pairs",
                  acc.count(primary_) && !descriptor_task_ ? int64_t(acc[primary_].second) : int64_t(items.size())}};
    std::string text;
    for (const auto& [name, sc] : acc) {
      const double v = sc.second > 0 ? sc.first / sc.second : std::nan("");
      line[name] = Finite(v);
      text += "  " + name.substr(5) + " " + std::to_string(v);
      if (name == primary_) res_.evaluations.push_back({step, v});
      if (name == "eval_nll") res_.eval_nll.push_back({step, v});
    }
    if (!acc.count(primary_)) {
      res_.evaluations.push_back({step, std::nan("")});
      line[primary_] = Finite(std::nan(""));
      if (!descriptor_task_) line["eval_pairs"] = 0;
    }
    WriteJsonLine(metrics_, line);
    if (o_.progress) std::cerr << "\n[eval] step " << step << ":" << text << " over " << items.size() << " pairs\n";
  }

  // The trained network as an official-layout .pth (rank 0).
  void Export() {
    if (!lead_) return;
    task_->module().to(at::kCPU);
    res_.exported = (out_ / ("dedode_" + std::string(TrainTaskName(o_.task)) + "_" + o_.preset + ".pth")).string();
    io::SaveStateDict(models::ModuleStateDict(task_->module()), res_.exported);
    if (o_.progress) std::cerr << "\nexported " << res_.exported << "\n";
  }

  const TrainerOptions& o_;
  const at::Device device_;
  ProcessGroup pg_;
  const bool lead_;
  const int world_;
  const bool descriptor_task_;
  const double hfrac_;
  const fs::path out_, ckpt_root_, metrics_;
  const std::string primary_;
  std::unique_ptr<MegaDepthDataset> mega_;
  std::unique_ptr<HomographyDataset> homog_;
  std::unique_ptr<PairSource> eval_set_;
  std::unique_ptr<Task> task_;
  std::vector<at::Tensor> params_;
  std::unique_ptr<torch::optim::AdamW> optim_;
  Checkpoint ck_;
  TrainResult res_;
  util::Clock::time_point t_run_, t_log_;
  int64_t pairs_since_log_ = 0;
};

TrainResult RunTraining(const TrainerOptions& o) {
  o.Check();
  if (o.threads > 0) at::set_num_threads(o.threads);
  util::CheckDeviceAvailable(o.device, "trainer");
  return TrainingRun(o).Run();
}

}  // namespace

TrainResult Train(const TrainerOptions& o) { return RunTraining(o); }

TrainResult TrainDetector(const TrainerOptions& o) {
  if (o.task != TrainTask::kDetector)
    throw std::invalid_argument(std::string("TrainDetector: options.task is ") + TrainTaskName(o.task));
  return RunTraining(o);
}

TrainResult TrainLightGlue(const TrainerOptions& o) {
  if (o.task != TrainTask::kLightGlue)
    throw std::invalid_argument(std::string("TrainLightGlue: options.task is ") + TrainTaskName(o.task));
  return RunTraining(o);
}

TrainResult TrainDescriptor(const TrainerOptions& o) {
  if (o.task != TrainTask::kDescriptor)
    throw std::invalid_argument(std::string("TrainDescriptor: options.task is ") + TrainTaskName(o.task));
  return RunTraining(o);
}

}  // namespace dedode::train
