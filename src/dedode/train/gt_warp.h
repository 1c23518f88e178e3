// Ground-truth dense warp from depth (official DeDoDe/utils.py get_gt_warp and warp_kpts,
// adapted by the official code from LoFTR): every pixel centre of view 1 on an H x W grid
// is lifted with view 1's depth, moved by T_1to2, projected with K2 and kept when it lands
// inside view 2 and view 2's depth there agrees (relative error < threshold).
//
// Coordinates: normalised (x, y) with pixel centres at -1 + (2i + 1) / n; a normalised x
// becomes the pixel w * (x + 1) / 2 of the depth map (w = its width), so K must be given
// at the depth map's resolution. Computed in float64 like the official code.
#pragma once

#include <ATen/core/Tensor.h>

#include <cstdint>

namespace dedode::train {

struct GtWarpOptions {
  double relative_depth_error_threshold = 0.05;  // |d2 - z| / d2 below this is consistent
  int64_t height = -1, width = -1;               // warp grid size; -1 = the depth map size
};

struct GtWarp {
  at::Tensor warp;   // (B, H, W, 4) float64: (x_1, y_1, x_2, y_2) normalised
  at::Tensor valid;  // (B, H, W) float32: 1 where the warp is valid
};

// depth1: (B, h1, w1), depth2: (B, h2, w2), T_1to2: (B, 4, 4) (or (B, 3, 4)),
// K1, K2: (B, 3, 3). Any floating dtype, any device.
GtWarp ComputeGtWarp(const at::Tensor& depth1, const at::Tensor& depth2, const at::Tensor& T_1to2,
                     const at::Tensor& K1, const at::Tensor& K2, const GtWarpOptions& options = {});

}  // namespace dedode::train
