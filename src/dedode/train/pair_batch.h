// A batch of image pairs with depth, intrinsics, relative pose and prior detections: what
// the official MegaDepth dataset (DeDoDe/datasets/megadepth.py, MegadepthScene) returns
// and KeyPointLoss.supervised_loss consumes.
//
// Conventions: K maps camera coordinates to pixels whose first pixel spans [0, 1) (its
// centre is 0.5), as in the official code (warp_kpts converts normalised x to
// w * (x + 1) / 2). T_1to2 maps camera-1 coordinates to camera-2 coordinates. Prior
// detections are pixel positions (x, y) in the same convention; rows with x <= 0 or
// y <= 0 (the official padding is -1, or 0) or outside the image are ignored.
#pragma once

#include <ATen/core/Tensor.h>

#include <string>
#include <vector>

namespace dedode::train {

struct PairBatch {
  at::Tensor im_A, im_B;                // (B, 3, H, W) float32 ImageNet-normalised
  at::Tensor depth_A, depth_B;          // (B, h, w) float32 z-depth, 0 = unknown
  at::Tensor K1, K2;                    // (B, 3, 3) float32 intrinsics at the image size
  at::Tensor T_1to2;                    // (B, 4, 4) float32 relative pose
  at::Tensor detections_A, detections_B;  // (B, N, 2) float32 prior detections in pixels
  std::vector<std::string> names_A, names_B;  // image identifiers (for logs)

  int64_t size() const { return im_A.defined() ? im_A.size(0) : 0; }
  // Checks shapes/dtypes of every field against each other; throws naming `where`.
  void Check(const char* where) const;
  // Concatenates batches along the batch dimension (all must have equal N detections).
  static PairBatch Cat(const std::vector<PairBatch>& parts);
  PairBatch To(const at::Device& device) const;
};

}  // namespace dedode::train
