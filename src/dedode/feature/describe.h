// Descriptions at keypoints (official DeDoDeDescriptor.describe_keypoints): bilinear
// grid_sample of the dense description grid at normalised keypoints, align_corners=False.
#pragma once

#include <ATen/core/Tensor.h>

namespace dedode::feature {

// grid: (B, D, H, W); keypoints: (B, K, 2) normalised (x, y). Returns (B, K, D) float32.
at::Tensor SampleDescriptions(const at::Tensor& grid, const at::Tensor& keypoints);

}  // namespace dedode::feature
