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
  void Check() const;                            // throws std::invalid_argument naming the bad option
};

struct GtWarp {
  at::Tensor warp;   // (B, H, W, 4) float64: (x_1, y_1, x_2, y_2) normalised
  at::Tensor valid;  // (B, H, W) float32: 1 where the warp is valid
};

// depth1: (B, h1, w1), depth2: (B, h2, w2), T_1to2: (B, 4, 4) (or (B, 3, 4)),
// K1, K2: (B, 3, 3). Any floating dtype, any device.
GtWarp ComputeGtWarp(const at::Tensor& depth1, const at::Tensor& depth2, const at::Tensor& T_1to2, const at::Tensor& K1,
                     const at::Tensor& K2, const GtWarpOptions& options = {});

// Warped keypoints and their validity.
struct KeypointWarp {
  at::Tensor warped;  // (B, L, 2) normalised (x, y) in view 2 (defined also where invalid)
  at::Tensor valid;   // (B, L) bool
};

// Official warp_kpts for keypoints (B, L, 2) normalised: bilinear depth of view 1 at the
// points, unproject with K1, move by T_1to2, project with K2 (+1e-4 in the denominator),
// valid = depth != 0, inside view 2 (0 < u < w2 - 1, 0 < v < h2 - 1 in pixels) and view 2's
// bilinear depth consistent (relative error < threshold). Computed in the promoted dtype of
// the inputs (the official descriptor loss runs it in float32; ComputeGtWarp in float64).
KeypointWarp WarpKeypointsByDepth(const at::Tensor& kpts, const at::Tensor& depth1, const at::Tensor& depth2,
                                  const at::Tensor& T_1to2, const at::Tensor& K1, const at::Tensor& K2,
                                  double relative_depth_error_threshold = 0.05);

// Official homog_transform: y = H x in homogeneous normalised coordinates, divided by
// (w + 1e-12). H: (B, 3, 3) normalised-coordinate homography. valid = |x|, |y| < 1 (inside
// view 2's image extent) and w > 0 (in front).
KeypointWarp WarpKeypointsByHomography(const at::Tensor& kpts, const at::Tensor& H);

// The dense warp of a homography on the height x width pixel-centre grid (float64, same
// layout as ComputeGtWarp), for homography training pairs.
GtWarp ComputeHomographyWarp(const at::Tensor& H, int64_t height, int64_t width);

}  // namespace dedode::train
