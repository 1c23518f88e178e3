// DeDoDe v2 training augmentation (../shared/papers/dedode_v2.tex, Sec. "Training"):
// each image of a pair is rotated by an independent random multiple of 90 degrees and the
// pair is jointly flipped horizontally with probability 1/2. The official flip code
// (MegadepthScene.horizontal_flip) is broken and was never enabled; this is our own.
//
// Every change is a pixel map x' = A x (homogeneous 3x3, pixel i spans [i, i + 1)):
//   horizontal flip of a W-wide image:     (x, y) -> (W - x, y)
//   quarter turn counter-clockwise (np.rot90, torch.rot90(k=1, dims=(H, W))) of a W-wide
//   image:                                  (x, y) -> (y, W - x)   (the output is H wide)
// The camera frame is unchanged: K becomes A K (no longer upper triangular after a turn,
// mirrored after a flip), depth values are permuted with the pixels, prior detections are
// mapped by A, and T_1to2 stays as it is. So the ground-truth warp of the augmented pair
// is exactly the augmented warp of the original pair (tested for all combinations).
#pragma once

#include <ATen/core/Tensor.h>

#include <opencv2/core.hpp>

#include <random>

namespace dedode::train {

struct AugmentOptions {
  bool rotate = true;  // independent k * 90 degree rotation per image (v2)
  bool flip = true;    // joint horizontal flip of the pair with probability 1/2 (v2)
  void Check() const;  // throws std::invalid_argument naming the bad option
};

struct PairAugmentation {
  int quarter_turns_A = 0, quarter_turns_B = 0;  // counter-clockwise, 0..3
  bool flip = false;                             // applied before the rotation
};

// One view's tensors. image (C, H, W), depth (H, W) of the same size, K (3, 3) at that
// size, detections (N, 2) pixels; padding rows (x <= 0 or y <= 0) stay padding (-1, -1).
struct ViewSample {
  at::Tensor image, depth, K, detections;
};

PairAugmentation SampleAugmentation(const AugmentOptions& options, std::mt19937_64& rng);

// The pixel map A of `flip` then `quarter_turns` for a width x height input.
cv::Matx33d AugmentationPixelMap(int quarter_turns, bool flip, int width, int height);

// Applies flip then rotation to one view in place.
void AugmentView(ViewSample* view, int quarter_turns, bool flip);

// Applies a pair augmentation to both views.
void AugmentPair(ViewSample* a, ViewSample* b, const PairAugmentation& aug);

}  // namespace dedode::train
