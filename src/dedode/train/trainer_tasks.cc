#include "dedode/train/trainer_tasks.h"

#include <ATen/ATen.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>

#include "dedode/feature/describe.h"
#include "dedode/feature/keypoints.h"
#include "dedode/feature/steerer.h"
#include "dedode/models/descriptor.h"
#include "dedode/models/detector.h"
#include "dedode/models/fused_net.h"
#include "dedode/models/load_preset.h"
#include "dedode/models/weights.h"
#include "dedode/train/descriptor_loss.h"
#include "dedode/train/gt_warp.h"
#include "dedode/train/keypoint_loss.h"
#include "dedode/train/lightglue_forward.h"
#include "dedode/train/lightglue_gt.h"
#include "dedode/train/lightglue_loss.h"
#include "dedode/train/steer_augment.h"
#include "dedode/util/fnv1a.h"

namespace dedode::train {

uint64_t Mix(uint64_t a, uint64_t b) {  // splitmix64 of a combination
  uint64_t z = a * 0x9E3779B97F4A7C15ULL + b + 0x632BE59BD9B4E019ULL;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

json Finite(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

uint64_t NameSeed(const std::string& name) { return util::Fnv1a64(name); }  // the same on every library

namespace {

class DetectorTask : public Task {
 public:
  DetectorTask(const TrainerOptions& o) : o_(o), model_(o.ModelConfig()) {}
  torch::nn::Module& module() override { return *model_; }
  std::vector<at::Tensor> encoder_params() override { return model_->encoder->parameters(); }
  std::vector<at::Tensor> decoder_params() override { return model_->decoder->parameters(); }
  at::Tensor Forward(const at::Tensor& images) override { return model_->forward(images); }
  StepResult Loss(const at::Tensor& logits, const PairBatch& batch, bool log_now, int world) override {
    KeyPointLossOptions lo = o_.loss;
    lo.compute_inliers = log_now;
    const KeyPointLossResult r = KeyPointLoss(logits.to(at::kFloat), batch, lo);
    StepResult s;
    s.objective = r.nll_term * double(world) + o_.loss.matchability_weight * r.matchability_term;
    const bool inl = std::isfinite(r.percent_inliers);
    s.metrics = {{"nll", r.joint_nll},
                 {"matchability", r.matchability},
                 {"inliers", inl ? r.percent_inliers : 0.0},
                 {"inlier_ranks", inl ? 1.0 : 0.0}};
    return s;
  }
  void Summarise(const std::map<std::string, double>& v, int world, json* line, double* loss) override {
    // Whole-batch values: NLL sums over ranks, the coverage term and the metric average.
    const double nll = v.at("nll"), match = v.at("matchability") / world;
    const double inl = v.at("inlier_ranks") > 0 ? v.at("inliers") / v.at("inlier_ranks") : std::nan("");
    *loss = nll + o_.loss.matchability_weight * match;
    (*line)["nll"] = nll;
    (*line)["matchability"] = match;
    (*line)["percent_inliers"] = Finite(inl);
  }
  void EvalPair(const PairBatch& b, EvalSums* acc) override {
    const at::Tensor logits = model_->forward(at::cat({b.im_A, b.im_B}));
    feature::KeypointOptions ko;
    ko.num_keypoints = std::min<int64_t>(o_.eval_keypoints, logits.size(2) * logits.size(3));
    const feature::Keypoints kp = feature::SampleKeypoints(feature::ScoreMap(logits.to(at::kFloat)), ko);
    // The evaluation keeps the default depth consistency (0.05), whatever the loss uses.
    const GtWarp g = BatchGtWarp(b, logits.size(2), logits.size(3), GtWarpOptions().relative_depth_error_threshold);
    const double share = KeypointInlierShare(kp.normalized.narrow(0, 0, 1), kp.normalized.narrow(0, 1, 1), g.warp,
                                             g.valid, o_.loss.inlier_threshold);
    if (std::isfinite(share)) Accumulate(acc, "eval_percent_inliers", share, 1);
  }
  std::string ProgressText(const json& l) override {
    char t[160];
    std::snprintf(t, sizeof t, "loss %.4f  inliers %.3f", l.at("loss").get<double>(),
                  l.at("percent_inliers").get<double>());
    return t;
  }

 private:
  const TrainerOptions& o_;
  models::DeDoDeDetector model_;
};

class DescriptorTask : public Task {
 public:
  DescriptorTask(const TrainerOptions& o, const at::Device& device)
      : o_(o), model_(o.ModelConfig()), detector_(models::LoadDetector(models::ResolveWeights(o.descriptor.detector))) {
    if (model_->is_g())
      throw std::invalid_argument("trainer: descriptor G training is not supported (use B, S or tiny)");
    detector_->to(device);
    detector_->eval();
    for (auto& p : detector_->parameters()) p.set_requires_grad(false);
    const int dim = model_->dim();
    if (o.descriptor.steerer == "C4") generator_ = feature::C4PermGenerator(dim).to(device);
    if (o.descriptor.steerer == "SO2") generator_ = feature::SO2SpreadGenerator(dim).to(device);
  }
  // Steerer training: the views of every pair rotated (RotateViews), B steered in the loss.
  void Augment(PairBatch& batch, uint64_t seed) override {
    if (o_.descriptor.steer_rotations.rotations != "none") RotateViews(batch, o_.descriptor.steer_rotations, seed);
  }
  torch::nn::Module& module() override { return *model_; }
  std::vector<at::Tensor> encoder_params() override { return model_->vgg->parameters(); }
  std::vector<at::Tensor> decoder_params() override { return model_->decoder->parameters(); }
  at::Tensor Forward(const at::Tensor& images) override {
    Detect(images, o_.descriptor.num_keypoints);
    return model_->forward(images);
  }
  StepResult Loss(const at::Tensor& grid, const PairBatch& batch, bool, int) override {
    const DescriptorLossResult r =
        DescriptorLoss(grid.to(at::kFloat), kA_, kB_, batch, o_.descriptor.loss, Steering(batch));
    StepResult s;
    s.objective = r.loss;
    s.pair_count = at::tensor({double(r.num_pairs)}, at::kDouble);
    s.metrics = {{"nll_sum", r.num_pairs > 0 ? r.nll * double(r.num_pairs) : 0.0}, {"gt_pairs", double(r.num_pairs)}};
    return s;
  }
  void Summarise(const std::map<std::string, double>& v, int, json* line, double* loss) override {
    *loss = v.at("gt_pairs") > 0 ? v.at("nll_sum") / v.at("gt_pairs") : std::nan("");  // mean over all pairs
    (*line)["nll"] = Finite(*loss);
    (*line)["gt_pairs"] = v.at("gt_pairs");
  }
  void EvalPair(const PairBatch& upright, EvalSums* acc) override {
    // Steerer training: the held-out pairs are rotated too (seeded by the pair's names, so
    // every evaluation sees the same rotations).
    PairBatch b = upright;
    if (o_.descriptor.steer_rotations.rotations != "none") {
      SteerAugmentOptions all = o_.descriptor.steer_rotations;
      all.probability = 1;
      RotateViews(b, all, NameSeed(b.names_A.empty() ? "" : b.names_A[0]));
    }
    const at::Tensor images = at::cat({b.im_A, b.im_B});
    Detect(images, o_.eval_keypoints);
    const at::Tensor grid = model_->forward(images).to(at::kFloat);
    const int64_t P = b.im_A.size(0);
    const at::Tensor dA = feature::SampleDescriptions(grid.narrow(0, 0, P), kA_);
    const at::Tensor dB = feature::SampleDescriptions(grid.narrow(0, P, P), kB_);
    const DescriptionQuality q = MeasureDescriptions(dA, dB, kA_, kB_, b, o_.descriptor.eval_pixels, images.size(3),
                                                     images.size(2), o_.descriptor.loss, Steering(b));
    if (std::isfinite(q.nll)) Accumulate(acc, "eval_nll", q.nll, 1);
    Accumulate(acc, "eval_mnn_precision", double(q.correct), double(q.mutual_nn));
    Accumulate(acc, "eval_gt_pairs", double(q.gt_pairs), 1);
  }
  std::string ProgressText(const json& l) override {
    char t[160];
    std::snprintf(t, sizeof t, "nll %.4f  gt pairs %.0f", l.at("nll").get<double>(), l.at("gt_pairs").get<double>());
    return t;
  }

 private:
  // The frozen detector's top-k keypoints of [A..., B...] (official detector.detect:
  // eval mode, softmax over all pixels, top-k with the coverage reweighting, no NMS).
  void Detect(const at::Tensor& images, int64_t count) {
    at::NoGradGuard no_grad;
    const at::Tensor logits = detector_->forward(images).to(at::kFloat);
    feature::KeypointOptions ko;
    ko.num_keypoints = std::min<int64_t>(count, logits.size(2) * logits.size(3));
    const at::Tensor k = feature::SampleKeypoints(feature::ScoreMap(logits), ko).normalized;
    const int64_t P = images.size(0) / 2;
    kA_ = k.narrow(0, 0, P);
    kB_ = k.narrow(0, P, P);
  }
  // The steering matrices of B's descriptions for a rotated batch (undefined otherwise).
  at::Tensor Steering(const PairBatch& b) const {
    if (!generator_.defined() || !b.rotation_A.defined()) return {};
    return SteeringMatrices(b.rotation_A, b.rotation_B, generator_, o_.descriptor.steerer == "SO2");
  }
  const TrainerOptions& o_;
  models::DeDoDeDescriptor model_;
  models::DeDoDeDetector detector_;
  at::Tensor generator_;  // the fixed steerer: C4 Perm step or SO2 Spread Lie generator (D, D)
  at::Tensor kA_, kB_;
};

// LightGlue on a frozen detector's top-k keypoints and a frozen descriptor's descriptions
// (glue-factory's two-view pipeline with cached features): ground truth from the batch's
// homography or depth + pose, glue-factory's loss; evaluation: precision and recall of
// filter_matches against that ground truth.
class LightGlueTask : public Task {
 public:
  LightGlueTask(const TrainerOptions& o, const at::Device& device) : o_(o) {
    models::PresetOptions po;
    po.announce_fallback = false;
    detector_ = models::LoadDetectorPreset(o.lightglue.detector, po);
    descriptor_ = models::LoadDescriptorPreset(o.lightglue.descriptor, po);
    if (descriptor_->is_g())
      throw std::invalid_argument("trainer: LightGlue training over descriptor G is not supported");
    for (torch::nn::Module* m :
         {static_cast<torch::nn::Module*>(detector_.get()), static_cast<torch::nn::Module*>(descriptor_.get())}) {
      m->eval();  // stays on the CPU: only the fused engines (their own copies on `device`) run
      for (auto& p : m->parameters()) p.set_requires_grad(false);
    }
    // The frozen networks run through the fused inference engine (BatchNorm folded, Winograd
    // encoder where available; descriptions sampled without the full-resolution grid).
    fused_detector_ = models::FusedNet::FromDetector(*detector_, models::Precision::kFloat32, device);
    fused_descriptor_ = models::FusedNet::FromDescriptor(*descriptor_, models::Precision::kFloat32, device);
    models::LightGlueConfig c;
    c.input_dim = descriptor_->dim();
    c.descriptor_dim = o.lightglue.descriptor_dim;
    c.n_layers = o.lightglue.n_layers;
    c.num_heads = o.lightglue.num_heads;
    net_ = models::LightGlue(c);
  }
  torch::nn::Module& module() override { return *net_; }
  std::vector<at::Tensor> encoder_params() override { return {}; }
  std::vector<at::Tensor> decoder_params() override { return net_->parameters(); }
  at::Tensor Forward(const at::Tensor& images) override {
    Features(images, o_.lightglue.num_keypoints);
    out_ = LightGlueForwardTrain(*net_, input_);
    return out_.desc0.back();
  }
  StepResult Loss(const at::Tensor&, const PairBatch& batch, bool, int world) override {
    const LightGlueGt gt = GroundTruth(batch);
    const LightGlueLossResult r = LightGlueLoss(*net_, out_, gt, o_.lightglue.loss);
    StepResult s;
    s.objective = r.loss;
    s.metrics = {{"last", r.last},
                 {"nll_pos", r.nll_pos},
                 {"nll_neg", r.nll_neg},
                 {"confidence", r.confidence},
                 {"num_matchable", r.num_matchable},
                 {"num_unmatchable", r.num_unmatchable}};
    (void)world;
    return s;
  }
  void Summarise(const std::map<std::string, double>& v, int world, json* line, double* loss) override {
    for (const char* k : {"last", "nll_pos", "nll_neg", "confidence", "num_matchable", "num_unmatchable"})
      (*line)[k] = v.at(k) / world;
    *loss = v.at("last") / world + v.at("confidence") / world;  // the logged loss: last-layer NLL + confidence
  }
  void EvalPair(const PairBatch& b, EvalSums* acc) override {
    Features(at::cat({b.im_A, b.im_B}), o_.eval_keypoints);
    out_ = LightGlueForwardTrain(*net_, input_);
    const int64_t L = net_->config().n_layers;
    const at::Tensor la = LightGlueLogAssignment(*net_, L - 1, out_.desc0.back(), out_.desc1.back());
    const LightGlueGt gt = GroundTruth(b);
    Accumulate(acc, "eval_nll", LightGlueNll(la, gt, o_.lightglue.loss.nll_balancing).mean().item<double>(), 1);
    // glue-factory filter_matches on the inner scores, then its matcher_metrics.
    const at::Tensor inner = la.narrow(1, 0, la.size(1) - 1).narrow(2, 0, la.size(2) - 1);
    const auto [max0, m0] = inner.max(2);
    const at::Tensor m1 = std::get<1>(inner.max(1));
    const at::Tensor mutual = m1.gather(1, m0) == at::arange(m0.size(1), m0.options()).unsqueeze(0);
    const at::Tensor valid = mutual & (at::exp(max0) > o_.lightglue.filter_threshold);
    const at::Tensor pred = at::where(valid, m0, at::full_like(m0, -1));
    const at::Tensor g = gt.matches0;
    Accumulate(acc, "eval_match_recall", ((pred == g) & (g > -1)).sum().item<double>(), (g > -1).sum().item<double>());
    Accumulate(acc, "eval_match_precision", ((pred == g) & (pred > -1) & (g >= -1)).sum().item<double>(),
               ((pred > -1) & (g >= -1)).sum().item<double>());
    Accumulate(acc, "eval_matches", (pred > -1).sum().item<double>(), double(pred.size(0)));
  }
  std::string ProgressText(const json& l) override {
    char t[160];
    std::snprintf(t, sizeof t, "nll %.4f  conf %.3f  matchable %.0f", l.at("last").get<double>(),
                  l.at("confidence").get<double>(), l.at("num_matchable").get<double>());
    return t;
  }

 private:
  // Keypoints (pixels, dedode's convention) and descriptions of [A..., B...] (no grad).
  void Features(const at::Tensor& images, int64_t count) {
    at::NoGradGuard no_grad;
    const int64_t P = images.size(0) / 2, H = images.size(2), W = images.size(3);
    const at::Tensor logits = fused_detector_.Forward(images).to(at::kFloat);
    feature::KeypointOptions ko;
    ko.num_keypoints = std::min<int64_t>(count, H * W);
    // The engine works in inference mode; clones are ordinary tensors autograd may save.
    const at::Tensor kn = feature::SampleKeypoints(feature::ScoreMap(logits), ko).normalized.clone();  // (2P, K, 2)
    const at::Tensor desc = fused_descriptor_.Describe(images, kn).clone();
    const at::Tensor px = (kn + 1) * at::tensor({W / 2.0, H / 2.0}, kn.options());  // official to_pixel_coords
    const at::Tensor size = at::tensor({double(W), double(H)}, kn.options()).expand({P, 2});
    input_.keypoints0 = px.narrow(0, 0, P);
    input_.keypoints1 = px.narrow(0, P, P);
    input_.descriptions0 = desc.narrow(0, 0, P);
    input_.descriptions1 = desc.narrow(0, P, P);
    input_.size0 = input_.size1 = size;
  }
  // Homography pairs: the normalised H in pixels; depth pairs: as glue-factory, depth at the
  // image's resolution (nearest) and intrinsics in its pixels, so the thresholds are image
  // pixels.
  LightGlueGt GroundTruth(const PairBatch& b) const {
    const at::Tensor& k0 = input_.keypoints0;
    const at::Tensor& k1 = input_.keypoints1;
    const double W = input_.size0[0][0].item<double>(), H = input_.size0[0][1].item<double>();
    if (b.has_homography()) {
      const at::Tensor N =
          at::tensor({2.0 / W, 0.0, -1.0, 0.0, 2.0 / H, -1.0, 0.0, 0.0, 1.0}, k0.options()).view({1, 3, 3});
      const at::Tensor Hpx = at::matmul(at::matmul(at::inverse(N), b.H_A_to_B.to(k0.options())), N);
      return LightGlueGtFromHomography(k0, k1, Hpx, o_.lightglue.homography_gt);
    }
    const int64_t h = b.depth_A.size(1), w = b.depth_A.size(2);
    auto resized = [&](const at::Tensor& d) {
      if (d.size(1) == int64_t(H) && d.size(2) == int64_t(W)) return d;
      return at::upsample_nearest2d(d.unsqueeze(1), {int64_t(H), int64_t(W)}).squeeze(1);
    };
    const at::Tensor S = at::tensor({W / w, 0.0, 0.0, 0.0, H / h, 0.0, 0.0, 0.0, 1.0}, k0.options()).view({1, 3, 3});
    return LightGlueGtFromDepth(k0, k1, resized(b.depth_A), resized(b.depth_B), at::matmul(S, b.K1.to(k0.options())),
                                at::matmul(S, b.K2.to(k0.options())), b.T_1to2, o_.lightglue.depth_gt);
  }
  const TrainerOptions& o_;
  models::DeDoDeDetector detector_{nullptr};
  models::DeDoDeDescriptor descriptor_{nullptr};
  models::FusedNet fused_detector_, fused_descriptor_;
  models::LightGlue net_{nullptr};
  LightGlueTrainInput input_;
  LightGlueTrainOutput out_;
};

}  // namespace

std::unique_ptr<Task> MakeTask(const TrainerOptions& o, const at::Device& device) {
  if (o.task == TrainTask::kLightGlue) return std::make_unique<LightGlueTask>(o, device);
  if (o.task == TrainTask::kDescriptor) return std::make_unique<DescriptorTask>(o, device);
  return std::make_unique<DetectorTask>(o);
}

}  // namespace dedode::train
