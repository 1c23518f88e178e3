#include "dedode/train/augment.h"

#include <ATen/ATen.h>

#include <stdexcept>
#include <string>

#include "dedode/models/state_dict.h"

namespace dedode::train {

void AugmentOptions::Check() const {}  // every combination of the two switches is valid

PairAugmentation SampleAugmentation(const AugmentOptions& o, std::mt19937_64& rng) {
  PairAugmentation a;
  std::uniform_int_distribution<int> turns(0, 3);
  std::bernoulli_distribution coin(0.5);
  // Draw all three numbers every time so the random stream does not depend on the options.
  const int ta = turns(rng), tb = turns(rng);
  const bool f = coin(rng);
  if (o.rotate) {
    a.quarter_turns_A = ta;
    a.quarter_turns_B = tb;
  }
  a.flip = o.flip && f;
  return a;
}

cv::Matx33d AugmentationPixelMap(int quarter_turns, bool flip, int width, int height) {
  if (quarter_turns < 0 || quarter_turns > 3)
    throw std::invalid_argument("augmentation: quarter_turns must be in 0..3, got " + std::to_string(quarter_turns));
  cv::Matx33d A = cv::Matx33d::eye();
  if (flip) A = cv::Matx33d(-1, 0, width, 0, 1, 0, 0, 0, 1) * A;
  double w = width, h = height;
  for (int k = 0; k < quarter_turns; ++k) {
    A = cv::Matx33d(0, 1, 0, -1, 0, w, 0, 0, 1) * A;
    std::swap(w, h);
  }
  return A;
}

void AugmentView(ViewSample* v, int quarter_turns, bool flip) {
  if (!v->image.defined() || v->image.dim() != 3) throw std::invalid_argument("AugmentView: image must be (C, H, W)");
  const int64_t H = v->image.size(1), W = v->image.size(2);
  if (!v->depth.defined() || v->depth.dim() != 2 || v->depth.size(0) != H || v->depth.size(1) != W)
    throw std::invalid_argument("AugmentView: depth must be (H, W) = (" + std::to_string(H) + ", " + std::to_string(W) +
                                "), got " + (v->depth.defined() ? models::ShapeString(v->depth.sizes()) : "undefined"));
  if (!v->K.defined() || v->K.sizes() != at::IntArrayRef({3, 3}))
    throw std::invalid_argument("AugmentView: K must be (3, 3)");
  if (!v->detections.defined() || v->detections.dim() != 2 || v->detections.size(1) != 2)
    throw std::invalid_argument("AugmentView: detections must be (N, 2)");
  const cv::Matx33d A = AugmentationPixelMap(quarter_turns, flip, int(W), int(H));
  if (flip) {
    v->image = v->image.flip({-1});
    v->depth = v->depth.flip({-1});
  }
  if (quarter_turns) {
    v->image = at::rot90(v->image, quarter_turns, {-2, -1});
    v->depth = at::rot90(v->depth, quarter_turns, {-2, -1});
  }
  v->image = v->image.contiguous();
  v->depth = v->depth.contiguous();
  const at::Tensor At = at::tensor(at::ArrayRef<double>(A.val, 9), at::kDouble).view({3, 3});
  v->K = at::matmul(At, v->K.to(at::kDouble)).to(v->K.scalar_type());
  const at::Tensor d = v->detections.to(at::kDouble);
  const at::Tensor pad = (d.select(-1, 0) <= 0) | (d.select(-1, 1) <= 0);
  at::Tensor mapped = at::matmul(d, At.narrow(0, 0, 2).narrow(1, 0, 2).t()) + At.narrow(0, 0, 2).select(1, 2);
  mapped = at::where(pad.unsqueeze(-1), at::full({}, -1.0, at::kDouble), mapped);
  v->detections = mapped.to(v->detections.scalar_type());
}

void AugmentPair(ViewSample* a, ViewSample* b, const PairAugmentation& aug) {
  AugmentView(a, aug.quarter_turns_A, aug.flip);
  AugmentView(b, aug.quarter_turns_B, aug.flip);
}

}  // namespace dedode::train
