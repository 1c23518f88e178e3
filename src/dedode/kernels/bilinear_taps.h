// Bilinear sampling as explicit taps (pixel, weight) on channels-last grids, so the
// sampled values of a large grid can be computed from a smaller one without building it.
//
// Coordinate conventions (PyTorch, align_corners=False, as the official DeDoDe code uses):
// - grid_sample: a normalised x in [-1, 1] is the pixel coordinate ((x + 1) * W - 1) / 2,
//   pixel centres at integers; taps outside the grid have weight 0 (zeros padding).
// - F.interpolate(bilinear) from w to W columns: output column X reads the input at
//   max((X + 0.5) * w / W - 0.5, 0), the right tap clamped to w - 1 (border replicate).
#pragma once

#include <ATen/core/Tensor.h>

namespace dedode::kernels {

// T taps per point: y, x (int64, inside the grid), weight (float32, 0 for taps that fell
// outside and were clamped). Shapes (B, K, T).
struct BilinearTaps {
  at::Tensor y, x, weight;
};

// grid_sample(bilinear, zeros, align_corners=False) taps of normalised points
// keypoints (B, K, 2) (x, y) on an H x W grid: T = 4.
BilinearTaps GridSampleTaps(const at::Tensor& keypoints, int64_t H, int64_t W);

// Composes `fine` (taps on an H x W grid) with bilinear upsampling (align_corners=False)
// from h x w to H x W: the taps on the h x w grid whose weighted sum equals sampling the
// upsampled grid. T becomes 4 x fine's T.
BilinearTaps ComposeUpsampleTaps(const BilinearTaps& fine, int64_t H, int64_t W, int64_t h, int64_t w);

// sum_t weight_t * grid[b, :, y_t, x_t] for a (B, C, h, w) channels-last grid (float32,
// bfloat16 or float16). Returns (B, K, C) float32. Works in chunks of points so the
// gathered rows stay small (bounded memory for any K).
at::Tensor GatherTaps(const at::Tensor& grid, const BilinearTaps& taps);

// sum_t weight_t (B, K): how much of a constant map the taps pick up (1 inside the grid).
at::Tensor TapWeightSum(const BilinearTaps& taps);

}  // namespace dedode::kernels
