#include "dedode/train/trainer.h"

#include <ATen/ATen.h>
#include <ATen/autocast_mode.h>
#include <nlohmann/json.hpp>
#include <torch/nn/modules/batchnorm.h>
#include <torch/nn/utils/clip_grad.h>
#include <torch/optim/adamw.h>
#include <torch/serialize.h>
#include <torch/version.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <stdexcept>

#include "dedode/feature/keypoints.h"
#include "dedode/io/checkpoint.h"
#include "dedode/models/detector.h"
#include "dedode/models/presets.h"
#include "dedode/models/state_dict.h"
#include "dedode/train/gt_warp.h"
#include "dedode/util/progress.h"
#include "dedode/util/stopwatch.h"
#include "dedode/util/weights.h"

namespace dedode::train {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// CUDA autocast switch across libtorch versions (per-device API from 2.4 on).
void SetCudaAutocast(bool on, at::ScalarType dtype) {
#if TORCH_VERSION_MAJOR > 2 || (TORCH_VERSION_MAJOR == 2 && TORCH_VERSION_MINOR >= 4)
  at::autocast::set_autocast_dtype(at::kCUDA, dtype);
  at::autocast::set_autocast_enabled(at::kCUDA, on);
#else
  at::autocast::set_autocast_gpu_dtype(dtype);
  at::autocast::set_enabled(on);
#endif
}

uint64_t Mix(uint64_t a, uint64_t b) {  // splitmix64 of a combination
  uint64_t z = a * 0x9E3779B97F4A7C15ULL + b + 0x632BE59BD9B4E019ULL;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

models::DecoderConfig PresetConfig(const std::string& p) {
  if (p == "L") return models::DetectorLConfig();
  if (p == "B") return models::DetectorBConfig();
  if (p == "tiny") return models::DetectorTinyConfig();
  throw std::invalid_argument("trainer: preset must be L, B or tiny, got '" + p + "'");
}

// torchvision vgg19_bn "features.<i>.*" (i < 40) into the detector's "encoder.layers.<i>.*",
// strictly: every encoder tensor must come from the file with the same shape.
void LoadVggEncoder(models::DeDoDeDetectorImpl& model, const std::string& path) {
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
      throw std::runtime_error(path + ": '" + src + "' has shape " + models::ShapeString(t->sizes()) + ", the encoder needs " +
                               models::ShapeString(tensor.sizes()));
    tensor = *t;
  }
  models::LoadStateDictStrict(model, merged, "encoder initialisation");
}

struct Checkpoint {
  fs::path dir;
  int64_t next_step = 0;
  double loss_scale = 65536;
  int64_t good_steps = 0;
};

json OptionsFingerprint(const TrainerOptions& o) {
  return {{"preset", o.preset}, {"num_pairs", o.num_pairs}, {"batch_size", o.batch_size}, {"seed", o.seed},
          {"sample_chunk_steps", o.sample_chunk_steps}};
}

void WriteJsonLine(const fs::path& path, const json& j) {
  std::ofstream f(path, std::ios::app);
  f << j.dump() << "\n";
}

double Finite(double v) { return std::isfinite(v) ? v : -1.0; }

}  // namespace

void TrainerOptions::Check() const {
  PresetConfig(preset);
  if (num_pairs < 1 || batch_size < 1) throw std::invalid_argument("trainer: num_pairs and batch_size must be >= 1");
  if (!(encoder_lr >= 0) || !(decoder_lr >= 0) || !(weight_decay >= 0))
    throw std::invalid_argument("trainer: learning rates and weight decay must be >= 0");
  if (!(grad_clip > 0)) throw std::invalid_argument("trainer: grad_clip must be > 0");
  if (device != "cpu" && device != "cuda") throw std::invalid_argument("trainer: device must be cpu or cuda, got '" + device + "'");
  if (precision != "fp32" && precision != "fp16" && precision != "bf16")
    throw std::invalid_argument("trainer: precision must be fp32, fp16 or bf16, got '" + precision + "'");
  if (precision != "fp32" && device != "cuda")
    throw std::invalid_argument("trainer: precision " + precision + " (autocast) needs --device cuda; CPU trains in fp32");
  if (sample_chunk_steps < 1 || log_every < 1 || eval_every < 0 || checkpoint_every < 0 || eval_pairs < 0 ||
      eval_keypoints < 1)
    throw std::invalid_argument("trainer: step counts must be >= 1 (eval_every, checkpoint_every, eval_pairs >= 0)");
  if (output_dir.empty()) throw std::invalid_argument("trainer: output_dir is empty");
  dist.Check();
  if (batch_size % dist.world_size != 0)
    throw std::invalid_argument("trainer: batch_size " + std::to_string(batch_size) + " is not divisible by world_size " +
                                std::to_string(dist.world_size));
  loss.Check();
  data.Check();
}

TrainResult TrainDetector(const TrainerOptions& o) {
  o.Check();
  if (o.threads > 0) at::set_num_threads(o.threads);
  const at::Device device(o.device == "cuda" ? at::kCUDA : at::kCPU);
  if (device.is_cuda() && !at::hasCUDA()) throw std::runtime_error("trainer: --device cuda but this libtorch has no CUDA");
  ProcessGroup pg(o.dist, device);
  const bool lead = pg.rank() == 0;
  const int world = pg.world_size();
  const int per_rank = o.batch_size / world;

  // Data.
  const MegaDepthDataset train_set(o.data);
  MegaDepthDatasetOptions eo = o.eval_data;
  if (eo.data_root.empty()) {
    eo = o.data;
    eo.split = "test";
    eo.augment.rotate = eo.augment.flip = false;
    eo.min_overlaps = {o.data.min_overlaps.front()};
  }
  std::unique_ptr<MegaDepthDataset> eval_set;
  if (o.eval_pairs > 0 && lead) eval_set = std::make_unique<MegaDepthDataset>(eo);

  // Model: same seed on every rank, then rank 0's weights broadcast.
  torch::manual_seed(o.seed);
  models::DeDoDeDetector model(PresetConfig(o.preset));
  if (!o.vgg19_bn_weights.empty()) LoadVggEncoder(*model, util::ResolveWeights(o.vgg19_bn_weights));
  if (!o.init_weights.empty())
    models::LoadStateDictStrict(*model, io::LoadStateDict(util::ResolveWeights(o.init_weights)), "a DeDoDe detector");
  model->to(device);
  {
    std::vector<at::Tensor> all;
    for (auto& p : model->parameters()) all.push_back(p.data());
    for (auto& b : model->buffers()) all.push_back(b);
    pg.Broadcast(all);
  }
  std::vector<torch::optim::OptimizerParamGroup> groups;
  groups.emplace_back(model->encoder->parameters(),
                      std::make_unique<torch::optim::AdamWOptions>(torch::optim::AdamWOptions(o.encoder_lr).weight_decay(o.weight_decay)));
  groups.emplace_back(model->decoder->parameters(),
                      std::make_unique<torch::optim::AdamWOptions>(torch::optim::AdamWOptions(o.decoder_lr).weight_decay(o.weight_decay)));
  torch::optim::AdamW optim(std::move(groups), torch::optim::AdamWOptions(o.decoder_lr).weight_decay(o.weight_decay));
  const double base_lr[2] = {o.encoder_lr, o.decoder_lr};
  std::vector<at::Tensor> params = model->parameters();

  // Resume.
  const fs::path out(o.output_dir), ckpt_root = out / "checkpoints";
  if (lead) fs::create_directories(ckpt_root);
  pg.Barrier();
  Checkpoint ck;
  const fs::path latest = ckpt_root / "latest";
  if (o.resume && fs::exists(latest)) {
    std::ifstream lf(latest);
    std::string name;
    lf >> name;
    ck.dir = ckpt_root / name;
    json st = json::parse(std::ifstream(ck.dir / "state.json"));
    if (st.at("options") != OptionsFingerprint(o))
      throw std::runtime_error((ck.dir / "state.json").string() + ": the checkpoint was made with options " +
                               st.at("options").dump() + ", this run has " + OptionsFingerprint(o).dump() +
                               " (use another output_dir or resume = false)");
    torch::load(model, (ck.dir / "model.pt").string(), device);
    torch::load(optim, (ck.dir / "optimizer.pt").string(), device);
    ck.next_step = st.at("next_step").get<int64_t>();
    ck.loss_scale = st.value("loss_scale", 65536.0);
    ck.good_steps = st.value("good_steps", int64_t(0));
    if (lead) std::cerr << "resuming from " << ck.dir.string() << " at step " << ck.next_step << "\n";
  }
  const int64_t total = o.TotalSteps();
  TrainResult res;
  res.first_step = ck.next_step;
  const fs::path metrics = out / "metrics.jsonl";

  auto save_checkpoint = [&](int64_t next_step) {
    if (!lead) return;
    char name[32];
    std::snprintf(name, sizeof name, "step_%08lld", static_cast<long long>(next_step));
    const fs::path dir = ckpt_root / name, tmp = ckpt_root / (std::string(name) + ".tmp");
    fs::remove_all(tmp);
    fs::create_directories(tmp);
    torch::save(model, (tmp / "model.pt").string());
    torch::save(optim, (tmp / "optimizer.pt").string());
    json st = {{"next_step", next_step}, {"options", OptionsFingerprint(o)}, {"loss_scale", ck.loss_scale},
               {"good_steps", ck.good_steps}};
    std::ofstream(tmp / "state.json") << st.dump(2) << "\n";
    fs::remove_all(dir);
    fs::rename(tmp, dir);
    std::ofstream(ckpt_root / "latest.tmp") << name << "\n";
    fs::rename(ckpt_root / "latest.tmp", latest);
  };

  auto evaluate = [&](int64_t step) {
    if (!eval_set) return;
    at::NoGradGuard no_grad;
    model->eval();
    const std::vector<int64_t> items = eval_set->SampleItems(o.eval_pairs, Mix(o.seed, 0xE7A1));
    double sum = 0;
    int64_t n = 0;
    for (size_t k = 0; k < items.size(); ++k) {
      const PairBatch b = eval_set->Get(items[k], Mix(o.seed ^ 0xE7A1, k)).To(device);
      const at::Tensor logits = model->forward(at::cat({b.im_A, b.im_B}));
      feature::KeypointOptions ko;
      ko.num_keypoints = std::min<int64_t>(o.eval_keypoints, logits.size(2) * logits.size(3));
      const feature::Keypoints kp = feature::SampleKeypoints(feature::ScoreMap(logits.to(at::kFloat)), ko);
      GtWarpOptions wo;
      wo.height = logits.size(2);
      wo.width = logits.size(3);
      const GtWarp g = ComputeGtWarp(b.depth_A, b.depth_B, b.T_1to2, b.K1, b.K2, wo);
      const double share = KeypointInlierShare(kp.normalized.narrow(0, 0, 1), kp.normalized.narrow(0, 1, 1), g.warp,
                                               g.valid, o.loss.inlier_threshold);
      if (std::isfinite(share)) {
        sum += share;
        ++n;
      }
    }
    const double v = n ? sum / double(n) : std::nan("");
    res.evaluations.push_back({step, v});
    WriteJsonLine(metrics, {{"step", step}, {"eval_percent_inliers", Finite(v)}, {"eval_pairs", n}});
    if (o.progress) std::cerr << "\n[eval] step " << step << ": held-out percent inliers " << v << " over " << n << " pairs\n";
  };

  if (ck.next_step == 0 && lead) {
    std::ofstream(metrics, std::ios::trunc).flush();
    evaluate(0);
  }

  // Pairs of a sampling chunk (cached).
  int64_t chunk_id = -1;
  std::vector<int64_t> chunk_items;
  auto items_for_step = [&](int64_t step) {
    const int64_t c = step / o.sample_chunk_steps;
    if (c != chunk_id) {
      chunk_id = c;
      chunk_items.clear();
      const int64_t need = o.sample_chunk_steps * o.batch_size;
      for (uint64_t round = 0; int64_t(chunk_items.size()) < need; ++round) {
        const auto draw = train_set.SampleItems(need - int64_t(chunk_items.size()), Mix(Mix(o.seed, uint64_t(c)), round));
        chunk_items.insert(chunk_items.end(), draw.begin(), draw.end());
      }
    }
    const int64_t off = (step % o.sample_chunk_steps) * o.batch_size;
    return std::vector<int64_t>(chunk_items.begin() + off, chunk_items.begin() + off + o.batch_size);
  };

  const bool autocast = device.is_cuda() && o.precision != "fp32";
  const bool scale_loss = device.is_cuda() && o.precision == "fp16";
  const auto t_run = util::Clock::now();
  auto t_log = util::Clock::now();
  int64_t pairs_since_log = 0;
  int64_t step = ck.next_step;
  for (; step < total; ++step) {
    if (o.stop_after_steps >= 0 && step - ck.next_step >= o.stop_after_steps) break;
    const double factor = 0.5 * (1 + std::cos(M_PI * double(step) / double(total)));  // CosineAnnealingLR(T_max = total)
    for (size_t g = 0; g < 2; ++g)
      static_cast<torch::optim::AdamWOptions&>(optim.param_groups()[g].options()).lr(base_lr[g] * factor);
    const std::vector<int64_t> items = items_for_step(step);
    std::vector<PairBatch> parts;
    for (int s = pg.rank() * per_rank; s < (pg.rank() + 1) * per_rank; ++s)
      parts.push_back(train_set.Get(items[size_t(s)], Mix(Mix(o.seed, uint64_t(step)), uint64_t(s) + 1)));
    const PairBatch batch = PairBatch::Cat(parts).To(device);
    model->train();
    if (!o.batchnorm_train)
      for (auto& m : model->modules(false))
        if (dynamic_cast<torch::nn::BatchNorm2dImpl*>(m.get())) m->eval();
    const bool log_now = (step + 1) % o.log_every == 0 || step + 1 == total;
    KeyPointLossOptions lo = o.loss;
    lo.compute_inliers = log_now;
    optim.zero_grad();
    at::Tensor logits;
    {
      if (autocast) SetCudaAutocast(true, o.precision == "fp16" ? at::kHalf : at::kBFloat16);
      logits = model->forward(at::cat({batch.im_A, batch.im_B}));
      if (autocast) {
        SetCudaAutocast(false, at::kFloat);
        at::autocast::clear_cache();
      }
    }
    const KeyPointLossResult r = KeyPointLoss(logits.to(at::kFloat), batch, lo);
    at::Tensor objective = r.nll_term * double(world) + o.loss.matchability_weight * r.matchability_term;
    if (scale_loss) objective = objective * ck.loss_scale;
    objective.backward();
    std::vector<at::Tensor> grads;
    for (auto& p : params)
      if (p.grad().defined()) grads.push_back(p.mutable_grad());
    pg.AllReduceMean(grads);
    bool finite = true;
    if (scale_loss) {
      for (auto& g : grads) g.div_(ck.loss_scale);
      at::Tensor bad = at::zeros({1}, at::TensorOptions().device(device));
      for (auto& g : grads) bad += (~at::isfinite(g)).sum();
      finite = bad.item<int64_t>() == 0;
    }
    const double grad_norm = torch::nn::utils::clip_grad_norm_(params, o.grad_clip);
    if (finite) {
      optim.step();
      if (scale_loss && ++ck.good_steps % 2000 == 0) ck.loss_scale *= 2;
    } else {
      ck.loss_scale /= 2;  // skip the step, as torch.cuda.amp.GradScaler
      ck.good_steps = 0;
    }
    // Whole-batch values: NLL sums over ranks, the coverage term and the metric average.
    at::Tensor vals = at::tensor({r.joint_nll, r.matchability, std::isfinite(r.percent_inliers) ? r.percent_inliers : 0.0,
                                  std::isfinite(r.percent_inliers) ? 1.0 : 0.0},
                                 at::kDouble);
    pg.AllReduceSum({vals});
    const double nll = vals[0].item<double>(), match = vals[1].item<double>() / world;
    const double inl = vals[3].item<double>() > 0 ? vals[2].item<double>() / vals[3].item<double>() : std::nan("");
    const double loss = nll + o.loss.matchability_weight * match;
    res.losses.push_back(loss);
    pairs_since_log += o.batch_size;
    if (!std::isfinite(loss)) throw std::runtime_error("trainer: loss became " + std::to_string(loss) + " at step " + std::to_string(step));
    if (log_now && lead) {
      const double dt = util::MsSince(t_log) / 1000;
      const double pps = dt > 0 ? double(pairs_since_log) / dt : 0;
      WriteJsonLine(metrics, {{"step", step + 1}, {"loss", loss}, {"nll", nll}, {"matchability", match},
                              {"percent_inliers", Finite(inl)}, {"lr_encoder", base_lr[0] * factor},
                              {"lr_decoder", base_lr[1] * factor}, {"grad_norm", grad_norm}, {"pairs_per_s", pps},
                              {"elapsed_s", util::MsSince(t_run) / 1000}, {"world_size", world}});
      if (o.progress) {
        char extra[160];
        std::snprintf(extra, sizeof extra, "loss %.4f  inliers %.3f  %.2f pairs/s", loss, inl, pps);
        std::cerr << "\r" << util::ProgressLine(step + 1 - ck.next_step, total - ck.next_step, util::MsSince(t_run) / 1000,
                                                "step " + std::to_string(step + 1) + "  " + extra)
                  << std::flush;
      }
      t_log = util::Clock::now();
      pairs_since_log = 0;
    }
    if (o.checkpoint_every > 0 && (step + 1) % o.checkpoint_every == 0 && step + 1 < total) save_checkpoint(step + 1);
    if (o.eval_every > 0 && (step + 1) % o.eval_every == 0 && step + 1 < total) evaluate(step + 1);
  }
  res.last_step = step;
  if (step != res.first_step) save_checkpoint(step);
  if (step == total) {
    evaluate(step);
    if (lead) {
      model->to(at::kCPU);
      res.exported = (out / ("dedode_detector_" + o.preset + ".pth")).string();
      io::SaveStateDict(models::ModuleStateDict(*model), res.exported);
      if (o.progress) std::cerr << "\nexported " << res.exported << "\n";
    }
  }
  pg.Barrier();
  return res;
}

namespace {

template <typename T>
void Take(const json& j, const char* key, T* v, std::vector<std::string>* seen) {
  if (j.contains(key)) {
    *v = j.at(key).get<T>();
    seen->push_back(key);
  }
}

void CheckKeys(const json& j, const std::vector<std::string>& seen, const std::string& where) {
  for (auto it = j.begin(); it != j.end(); ++it)
    if (std::find(seen.begin(), seen.end(), it.key()) == seen.end())
      throw std::invalid_argument(where + ": unknown option '" + it.key() + "'");
}

MegaDepthDatasetOptions ReadData(const json& j, MegaDepthDatasetOptions d, const std::string& where) {
  std::vector<std::string> s;
  Take(j, "data_root", &d.data_root, &s);
  Take(j, "split", &d.split, &s);
  Take(j, "scenes", &d.scenes, &s);
  Take(j, "test_scenes", &d.test_scenes, &s);
  Take(j, "ignore_loftr_scenes", &d.ignore_loftr_scenes, &s);
  Take(j, "ignore_imc21_scenes", &d.ignore_imc21_scenes, &s);
  Take(j, "min_overlaps", &d.min_overlaps, &s);
  Take(j, "max_overlap", &d.max_overlap, &s);
  Take(j, "max_pairs_per_scene", &d.max_pairs_per_scene, &s);
  Take(j, "scene_weight_alpha", &d.scene_weight_alpha, &s);
  Take(j, "width", &d.width, &s);
  Take(j, "height", &d.height, &s);
  Take(j, "shake", &d.shake, &s);
  Take(j, "max_detections", &d.max_detections, &s);
  Take(j, "prior_detections", &d.prior_detections, &s);
  Take(j, "detections_dir", &d.detections_dir, &s);
  Take(j, "rotate", &d.augment.rotate, &s);
  Take(j, "flip", &d.augment.flip, &s);
  Take(j, "seed", &d.seed, &s);
  CheckKeys(j, s, where);
  return d;
}

}  // namespace

TrainerOptions ReadTrainerConfig(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw std::runtime_error(path + ": cannot open the training config");
  json j;
  try {
    j = json::parse(f);
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": not valid JSON: " + e.what());
  }
  if (!j.is_object()) throw std::runtime_error(path + ": the config must be a JSON object");
  TrainerOptions o;
  std::vector<std::string> s;
  try {
    Take(j, "preset", &o.preset, &s);
    Take(j, "init_weights", &o.init_weights, &s);
    Take(j, "vgg19_bn_weights", &o.vgg19_bn_weights, &s);
    Take(j, "num_pairs", &o.num_pairs, &s);
    Take(j, "batch_size", &o.batch_size, &s);
    Take(j, "encoder_lr", &o.encoder_lr, &s);
    Take(j, "decoder_lr", &o.decoder_lr, &s);
    Take(j, "weight_decay", &o.weight_decay, &s);
    Take(j, "grad_clip", &o.grad_clip, &s);
    Take(j, "batchnorm_train", &o.batchnorm_train, &s);
    Take(j, "device", &o.device, &s);
    Take(j, "precision", &o.precision, &s);
    Take(j, "threads", &o.threads, &s);
    Take(j, "sample_chunk_steps", &o.sample_chunk_steps, &s);
    Take(j, "log_every", &o.log_every, &s);
    Take(j, "eval_every", &o.eval_every, &s);
    Take(j, "eval_pairs", &o.eval_pairs, &s);
    Take(j, "eval_keypoints", &o.eval_keypoints, &s);
    Take(j, "checkpoint_every", &o.checkpoint_every, &s);
    Take(j, "stop_after_steps", &o.stop_after_steps, &s);
    Take(j, "resume", &o.resume, &s);
    Take(j, "progress", &o.progress, &s);
    Take(j, "output_dir", &o.output_dir, &s);
    Take(j, "seed", &o.seed, &s);
    if (j.contains("loss")) {
      const json& l = j.at("loss");
      std::vector<std::string> ls;
      Take(l, "smoothing_size", &o.loss.smoothing_size, &ls);
      Take(l, "num_matches", &o.loss.num_matches, &ls);
      Take(l, "nms_size", &o.loss.nms_size, &ls);
      Take(l, "topk_per_pair", &o.loss.topk_per_pair, &ls);
      Take(l, "matchability_weight", &o.loss.matchability_weight, &ls);
      Take(l, "detection_weight", &o.loss.detection_weight, &ls);
      Take(l, "relative_depth_error_threshold", &o.loss.relative_depth_error_threshold, &ls);
      Take(l, "inlier_samples", &o.loss.inlier_samples, &ls);
      Take(l, "inlier_threshold", &o.loss.inlier_threshold, &ls);
      CheckKeys(l, ls, path + ": loss");
      s.push_back("loss");
    }
    if (j.contains("data")) {
      o.data = ReadData(j.at("data"), o.data, path + ": data");
      s.push_back("data");
    }
    if (j.contains("eval_data")) {
      o.eval_data = ReadData(j.at("eval_data"), o.eval_data, path + ": eval_data");
      s.push_back("eval_data");
    }
    if (j.contains("dist")) {
      const json& d = j.at("dist");
      std::vector<std::string> ds;
      Take(d, "rank", &o.dist.rank, &ds);
      Take(d, "world_size", &o.dist.world_size, &ds);
      Take(d, "master_addr", &o.dist.master_addr, &ds);
      Take(d, "master_port", &o.dist.master_port, &ds);
      Take(d, "backend", &o.dist.backend, &ds);
      Take(d, "timeout_s", &o.dist.timeout_s, &ds);
      CheckKeys(d, ds, path + ": dist");
      s.push_back("dist");
    }
  } catch (const json::exception& e) {
    throw std::runtime_error(path + ": bad value: " + e.what());
  }
  CheckKeys(j, s, path);
  return o;
}

}  // namespace dedode::train
