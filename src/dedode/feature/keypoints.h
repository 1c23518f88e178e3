// Keypoint sampling from a detector's logits (official DeDoDe/utils.py sample_keypoints,
// called by DeDoDeDetector.detect with sample_topk=True, increase_coverage=True).
//
// Coordinates: normalised (x, y) in [-1, 1]; the centre of pixel column i of a W-wide map
// is x = -1 + (2i + 1) / W (torch.linspace(-1 + 1/W, 1 - 1/W, W)). Pixel coordinates are
// x_px = W * (x + 1) / 2, so pixel i spans [i, i + 1) and its centre is i + 0.5.
#pragma once

#include <ATen/core/Tensor.h>

#include <cstdint>

namespace dedode::feature {

struct KeypointOptions {
  int64_t num_keypoints = 10000;  // top-k count per image (official detect default)
  bool increase_coverage = true;  // divide by sqrt of a 51-tap Gaussian local density
  bool use_nms = false;           // keep only 3x3 local maxima (nms_size) before top-k
  int nms_size = 3;               // NMS window (odd)
  bool remove_borders = false;    // zero the scores of the outermost `border` pixels
  int border = 4;                 // border width in pixels for remove_borders

  void Check() const;  // throws std::invalid_argument on a bad option
};

struct Keypoints {
  at::Tensor normalized;  // (B, K, 2) float32, (x, y) in [-1, 1]
  at::Tensor scores;      // (B, K) score of each keypoint: the score map after coverage reweighting (the
                          // official "confidence")
};

// Softmax of (B, 1, H, W) logits over all pixels: (B, H, W) probabilities.
at::Tensor ScoreMap(const at::Tensor& logits);

// Top-k keypoints of a (B, H, W) score map. K larger than H * W is an error.
Keypoints SampleKeypoints(const at::Tensor& scoremap, const KeypointOptions& options);

// (B, H*W, 2) normalised pixel-centre grid in row-major pixel order (official get_grid).
at::Tensor PixelCentreGrid(int64_t batch, int64_t height, int64_t width, const at::TensorOptions& options);

// Normalised -> pixel coordinates for an image of width x height (official to_pixel_coords).
at::Tensor ToPixelCoords(const at::Tensor& normalized, double width, double height);
// Pixel -> normalised coordinates (official to_normalized_coords).
at::Tensor ToNormalizedCoords(const at::Tensor& pixels, double width, double height);

}  // namespace dedode::feature
