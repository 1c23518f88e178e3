#include "dedode/feature/keypoints.h"

#include <ATen/ATen.h>

#include <stdexcept>
#include <string>

namespace dedode::feature {

void KeypointOptions::Check() const {
  if (num_keypoints <= 0)
    throw std::invalid_argument("num_keypoints must be positive, got " + std::to_string(num_keypoints));
  if (nms_size < 1 || nms_size % 2 == 0)
    throw std::invalid_argument("nms_size must be odd and positive, got " + std::to_string(nms_size));
  if (border < 0) throw std::invalid_argument("border must be >= 0");
}

at::Tensor ScoreMap(const at::Tensor& logits) {
  if (logits.dim() != 4 || logits.size(1) != 1)
    throw std::invalid_argument("ScoreMap: expected logits of shape (B, 1, H, W)");
  const int64_t B = logits.size(0), H = logits.size(2), W = logits.size(3);
  return logits.contiguous().reshape({B, H * W}).to(at::kFloat).softmax(-1).reshape({B, H, W});
}

at::Tensor PixelCentreGrid(int64_t B, int64_t H, int64_t W, const at::TensorOptions& opt) {
  at::Tensor ys = at::linspace(-1 + 1.0 / H, 1 - 1.0 / H, H, opt);
  at::Tensor xs = at::linspace(-1 + 1.0 / W, 1 - 1.0 / W, W, opt);
  at::Tensor grid = at::stack({xs.view({1, W}).expand({H, W}), ys.view({H, 1}).expand({H, W})}, -1);
  return grid.reshape({1, H * W, 2}).expand({B, H * W, 2});
}

Keypoints SampleKeypoints(const at::Tensor& scoremap_in, const KeypointOptions& o) {
  o.Check();
  if (scoremap_in.dim() != 3) throw std::invalid_argument("SampleKeypoints: expected a (B, H, W) score map");
  const int64_t B = scoremap_in.size(0), H = scoremap_in.size(1), W = scoremap_in.size(2);
  if (o.num_keypoints > H * W)
    throw std::invalid_argument("num_keypoints = " + std::to_string(o.num_keypoints) + " exceeds the " +
                                std::to_string(H * W) + " pixels of the " + std::to_string(W) + "x" +
                                std::to_string(H) + " score map");
  at::Tensor scoremap = scoremap_in.to(at::kFloat);
  if (o.increase_coverage) {
    // exp(-linspace(-2, 2, 51)^2), applied separably along x then y with zero padding 25.
    at::Tensor w = (-at::linspace(-2, 2, 51, scoremap.options()).pow(2)).exp();
    at::Tensor x = (scoremap.unsqueeze(1) + 1e-6) * 10000;
    x = at::conv2d(x, w.view({1, 1, 1, 51}), at::Tensor(), at::IntArrayRef{1, 1}, at::IntArrayRef{0, 25});
    at::Tensor density =
        at::conv2d(x, w.view({1, 1, 51, 1}), at::Tensor(), at::IntArrayRef{1, 1}, at::IntArrayRef{25, 0}).squeeze(1);
    scoremap = scoremap * (density + 1e-8).pow(-0.5);
  }
  if (o.use_nms) {
    at::Tensor m =
        at::max_pool2d(scoremap.unsqueeze(1), {o.nms_size, o.nms_size}, {1, 1}, {o.nms_size / 2, o.nms_size / 2})
            .squeeze(1);
    scoremap = scoremap * (scoremap == m);
  }
  if (o.remove_borders && o.border > 0) {
    at::Tensor frame = at::zeros_like(scoremap);
    if (H > 2 * o.border && W > 2 * o.border)
      frame.narrow(1, o.border, H - 2 * o.border).narrow(2, o.border, W - 2 * o.border).fill_(1);
    scoremap = scoremap * frame;
  }
  at::Tensor flat = scoremap.reshape({B, H * W});
  auto [values, inds] = at::topk(flat, o.num_keypoints, -1);
  at::Tensor grid = PixelCentreGrid(B, H, W, scoremap.options());
  Keypoints k;
  k.normalized = at::gather(grid, 1, inds.unsqueeze(-1).expand({B, o.num_keypoints, 2}));
  k.scores = values;
  return k;
}

at::Tensor ToPixelCoords(const at::Tensor& n, double width, double height) {
  return at::stack({width * (n.select(-1, 0) + 1) / 2, height * (n.select(-1, 1) + 1) / 2}, -1);
}

at::Tensor ToNormalizedCoords(const at::Tensor& p, double width, double height) {
  return at::stack({2 * p.select(-1, 0) / width - 1, 2 * p.select(-1, 1) / height - 1}, -1);
}

}  // namespace dedode::feature
