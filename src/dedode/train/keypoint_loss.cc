#include "dedode/train/keypoint_loss.h"

#include <ATen/ATen.h>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "dedode/feature/keypoints.h"
#include "dedode/models/state_dict.h"

namespace dedode::train {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Normalised 1-D Gaussian exp(-x^2 / (2 sigma^2)) on linspace(-r, r, n), shaped (1, 1, 1, n).
at::Tensor GaussianRow(int n, double r, double sigma, const at::TensorOptions& opt) {
  at::Tensor x = at::linspace(-r, r, n, opt);
  at::Tensor g = (-(x * x) / (2 * sigma * sigma)).exp();
  return (g / g.sum()).view({1, 1, 1, n});
}

// Separable blur as the official code writes it: row kernel with padding (pad_row_h, pad_row_w),
// then the transposed kernel with padding (pad_col_h, pad_col_w).
at::Tensor Blur(const at::Tensor& x, const at::Tensor& row, int64_t pr_h, int64_t pr_w, int64_t pc_h, int64_t pc_w) {
  at::Tensor y = at::conv2d(x, row, {}, 1, {pr_h, pr_w});
  return at::conv2d(y, row.transpose(-1, -2), {}, 1, {pc_h, pc_w});
}

at::Tensor MaskedLogSoftmax(const at::Tensor& logits, const at::Tensor& mask) {
  return at::where(mask, logits, at::full({}, -kInf, logits.options())).log_softmax(-1);
}

// Official compute_detection_img: 1 at the (truncated) pixel of each legit detection,
// blurred by a 5-tap Gaussian of std 1/2 px (its padding leaves a 2-px zero border in x).
at::Tensor DetectionImages(const at::Tensor& detections, int64_t H, int64_t W) {
  const int64_t B = detections.size(0);
  const at::Tensor d = detections.to(at::kFloat);
  const at::Tensor x = d.select(-1, 0), y = d.select(-1, 1);
  const at::Tensor legit = (x > 0) * (y > 0) * (x < W) * (y < H);
  at::Tensor img = at::zeros({B, H * W}, d.options());
  const at::Tensor idx = (y.to(at::kLong) * W + x.to(at::kLong)).clamp(0, H * W - 1);
  img.scatter_(1, idx, legit.to(at::kFloat), "add");
  img = (img > 0).to(at::kFloat).view({B, 1, H, W});
  const at::Tensor g = GaussianRow(5, 2.0, 0.5, d.options());
  return Blur(img, g, 2, 0, 0, 2);
}

}  // namespace

KeyPointLossOptions KeyPointLossOptions::V1() {
  KeyPointLossOptions o;
  o.nms_size = 0;
  o.topk_per_pair = false;
  return o;
}

KeyPointLossOptions KeyPointLossOptions::V2() { return KeyPointLossOptions(); }

void KeyPointLossOptions::Check() const {
  if (smoothing_size < 1 || smoothing_size % 2 == 0)
    throw std::invalid_argument("KeyPointLoss: smoothing_size must be odd and >= 1, got " +
                                std::to_string(smoothing_size));
  if (num_matches < 1)
    throw std::invalid_argument("KeyPointLoss: num_matches must be >= 1, got " + std::to_string(num_matches));
  if (nms_size < 0 || (nms_size > 0 && nms_size % 2 == 0))
    throw std::invalid_argument("KeyPointLoss: nms_size must be 0 (off) or odd, got " + std::to_string(nms_size));
  if (!(detection_weight >= 0) || !(matchability_weight >= 0))
    throw std::invalid_argument("KeyPointLoss: weights must be >= 0");
  if (inlier_samples < 1 || !(inlier_threshold > 0))
    throw std::invalid_argument("KeyPointLoss: inlier_samples must be >= 1 and inlier_threshold > 0");
}

double PercentInliers(const at::Tensor& p_A, const at::Tensor& p_B, const at::Tensor& warp_A_to_B,
                      const at::Tensor& valid_A_to_B, int64_t samples, double threshold) {
  at::NoGradGuard no_grad;
  const int64_t H = p_A.size(1), W = p_A.size(2);
  feature::KeypointOptions ko;
  ko.num_keypoints = std::min<int64_t>(samples, H * W);
  ko.increase_coverage = false;
  const at::Tensor kA = feature::SampleKeypoints(p_A.to(at::kFloat), ko).normalized;  // (B, K, 2)
  const at::Tensor kB = feature::SampleKeypoints(p_B.to(at::kFloat), ko).normalized;
  return KeypointInlierShare(kA, kB, warp_A_to_B, valid_A_to_B, threshold);
}

double KeypointInlierShare(const at::Tensor& kA, const at::Tensor& kB, const at::Tensor& warp_A_to_B,
                           const at::Tensor& valid_A_to_B, double threshold) {
  at::NoGradGuard no_grad;
  const int64_t B = valid_A_to_B.size(0), H = valid_A_to_B.size(1), W = valid_A_to_B.size(2);
  if (kA.dim() != 3 || kB.dim() != 3 || kA.size(0) != B || kB.size(0) != B || kA.size(2) != 2 || kB.size(2) != 2)
    throw std::invalid_argument("KeypointInlierShare: keypoints must be (B, K, 2) for the B pairs of the warp");
  const at::Tensor grid = kA.to(at::kFloat).unsqueeze(2);  // (B, K, 1, 2)
  const at::Tensor kA_to_B =
      at::grid_sampler(warp_A_to_B.narrow(-1, 2, 2).to(at::kFloat).permute({0, 3, 1, 2}), grid, 0, 0, false)
          .select(-1, 0)
          .transpose(1, 2);  // (B, K, 2)
  const at::Tensor legit = at::grid_sampler(valid_A_to_B.to(at::kFloat).view({B, 1, H, W}), grid, 0, 0, false)
                               .select(1, 0)
                               .select(-1, 0);  // (B, K)
  const at::Tensor nearest = std::get<0>(at::cdist(kA_to_B, kB.to(at::kFloat)).min(-1));
  const at::Tensor sel = nearest.masked_select(legit > 0);
  if (sel.numel() == 0) return std::nan("");
  return (sel < threshold).to(at::kDouble).mean().item<double>();
}

GtWarp BatchGtWarp(const PairBatch& batch, int64_t H, int64_t W, double threshold, bool b_to_a) {
  if (batch.has_homography()) {
    // Homography pairs: every pixel of A has a ground-truth position in B; it is valid
    // where it lands inside B (train/gt_warp.h).
    const at::Tensor Hd = batch.H_A_to_B.to(at::kDouble);
    return ComputeHomographyWarp(b_to_a ? at::inverse(Hd) : Hd, H, W);
  }
  GtWarpOptions wo;
  wo.height = H;
  wo.width = W;
  wo.relative_depth_error_threshold = threshold;
  if (!b_to_a) return ComputeGtWarp(batch.depth_A, batch.depth_B, batch.T_1to2, batch.K1, batch.K2, wo);
  return ComputeGtWarp(batch.depth_B, batch.depth_A,
                       at::inverse(batch.T_1to2.to(at::kDouble)).to(batch.T_1to2.scalar_type()), batch.K2, batch.K1,
                       wo);
}

KeyPointLossResult KeyPointLoss(const at::Tensor& logits, const PairBatch& batch, const KeyPointLossOptions& o) {
  o.Check();
  if (!logits.defined() || logits.dim() != 4 || logits.size(1) != 1 || logits.size(0) % 2 != 0)
    throw std::invalid_argument("KeyPointLoss: expected logits of shape (2B, 1, H, W), got " +
                                (logits.defined() ? models::ShapeString(logits.sizes()) : std::string("undefined")));
  const int64_t P = logits.size(0) / 2, H = logits.size(2), W = logits.size(3), HW = H * W, B = 2 * P;
  const at::Tensor& per_pair = batch.has_homography() ? batch.H_A_to_B : batch.depth_A;
  if (!per_pair.defined() || per_pair.size(0) != P)
    throw std::invalid_argument("KeyPointLoss: the batch has " +
                                std::to_string(per_pair.defined() ? per_pair.size(0) : 0) + " pairs but the logits " +
                                std::to_string(P));
  if (!batch.detections_A.defined() || batch.detections_A.dim() != 3 || batch.detections_A.size(0) != P ||
      batch.detections_A.size(-1) != 2 || !batch.detections_B.defined() ||
      batch.detections_B.sizes() != batch.detections_A.sizes())
    throw std::invalid_argument("KeyPointLoss: detections_A and detections_B must both be (B, N, 2)");
  const at::TensorOptions fopt = logits.options().dtype(at::kFloat);

  const GtWarp ab = BatchGtWarp(batch, H, W, o.relative_depth_error_threshold);
  const GtWarp ba = BatchGtWarp(batch, H, W, o.relative_depth_error_threshold, /*b_to_a=*/true);
  const at::Tensor lg = logits.to(at::kFloat);
  const at::Tensor lg_A = lg.narrow(0, 0, P), lg_B = lg.narrow(0, P, P);
  const at::Tensor grid = at::cat({ab.warp, ba.warp}).narrow(-1, 2, 2).to(at::kFloat);  // (B, H, W, 2)
  const at::Tensor mask = at::cat({ab.valid, ba.valid}).view({B, HW}) == 1;

  // Prior detections: own image and the other view's warped in (bicubic, as official).
  const at::Tensor det = DetectionImages(at::cat({batch.detections_A, batch.detections_B}), H, W).to(fopt);
  const at::Tensor det_other = at::cat({det.narrow(0, P, P), det.narrow(0, 0, P)});
  const at::Tensor det_warped = at::grid_sampler(det_other, grid, /*bicubic*/ 2, 0, false);
  const at::Tensor lg_other = at::cat({lg_B, lg_A});
  const at::Tensor lg_warped = at::grid_sampler(lg_other, grid, 2, 0, false).view({B, HW});
  const at::Tensor lg_own = lg.view({B, HW});

  // Joint negative log-likelihood (compute_joint_neg_log_likelihood).
  const at::Tensor log_p_own = MaskedLogSoftmax(lg_own, mask);
  const at::Tensor log_p_warped = MaskedLogSoftmax(lg_warped, mask);
  const at::Tensor zero = at::zeros({}, fopt);
  at::Tensor target = (log_p_own + log_p_warped).detach() +
                      o.detection_weight * at::where(mask, det.view({B, HW}), zero) +
                      o.detection_weight * at::where(mask, det_warped.view({B, HW}), zero);
  if (o.nms_size > 0) {
    const at::Tensor t4 = target.view({B, 1, H, W});
    const at::Tensor mx = at::max_pool2d(t4, {o.nms_size, o.nms_size}, {1, 1}, {o.nms_size / 2, o.nms_size / 2});
    target = at::where(t4 == mx, t4, at::full({}, -kInf, fopt)).view({B, HW});
  }
  at::Tensor kth;
  if (o.topk_per_pair) {
    if (o.num_matches > HW) throw std::invalid_argument("KeyPointLoss: num_matches exceeds the pixels per image");
    kth = -std::get<0>((-target).kthvalue(o.num_matches, -1)).unsqueeze(-1);
  } else {
    kth = -std::get<0>((-target).flatten().kthvalue(B * o.num_matches, -1));
  }
  const at::Tensor p_target = (target > kth).to(at::kFloat) / double(o.num_matches);
  const at::Tensor nll =
      -(at::where(mask, log_p_own, zero) * p_target).sum() - (at::where(mask, log_p_warped, zero) * p_target).sum();

  // Coverage term (compute_matchability).
  const at::Tensor kp = lg_own.softmax(-1);  // (B, HW), one prototype
  const int64_t r = o.smoothing_size / 2;
  const at::Tensor g = GaussianRow(o.smoothing_size, 1.0, 0.5, fopt);
  const at::Tensor smooth_kp = Blur(kp.view({B, 1, H, W}), g, r, 0, 0, r);
  const at::Tensor log_p_hat = (smooth_kp + 1e-8).log().view({B, HW}).log_softmax(-1);
  // Homography pairs have ground truth everywhere: "has depth" is 1 at every pixel.
  at::Tensor has_depth;
  if (batch.has_homography()) {
    has_depth = at::ones({B, 1, H, W}, fopt);
  } else {
    at::Tensor depth = at::cat({batch.depth_A.unsqueeze(1), batch.depth_B.unsqueeze(1)}).to(fopt);
    depth = at::upsample_bilinear2d(depth, {H, W}, false);
    has_depth = (depth > 0).to(at::kFloat);
  }
  const at::Tensor smooth_depth = Blur(has_depth, g, 0, r, r, 0).view({B, HW});
  const at::Tensor depth_mass = smooth_depth.sum(-1, true);
  // Images without any depth would make the official term NaN; they are left out.
  const at::Tensor rows = (depth_mass.squeeze(-1) > 0);
  const int64_t n_rows = rows.sum().item<int64_t>();
  at::Tensor match = zero;
  if (n_rows > 0) {
    const at::Tensor p = smooth_depth / depth_mass.clamp_min(1e-30);
    const at::Tensor per_row = -(log_p_hat * p).sum(-1) + ((p + 1e-12).log() * p).sum(-1);
    match = at::where(rows, per_row, zero).sum() / double(n_rows);
  }

  KeyPointLossResult res;
  res.nll_term = nll;
  res.matchability_term = match;
  res.loss = nll + o.matchability_weight * match;
  res.joint_nll = nll.item<double>();
  res.matchability = match.item<double>();
  if (o.compute_inliers) {
    at::NoGradGuard no_grad;
    const at::Tensor pA = kp.narrow(0, 0, P).view({P, H, W}), pB = kp.narrow(0, P, P).view({P, H, W});
    res.percent_inliers = PercentInliers(pA, pB, ab.warp, ab.valid, o.inlier_samples, o.inlier_threshold);
  }
  return res;
}

}  // namespace dedode::train
