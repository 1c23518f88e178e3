// Homography training pairs from a folder of photos: a second source of training pairs
// next to the MegaDepth layout (train/megadepth_dataset.h), with the exact warp as ground
// truth (PairBatch::H_A_to_B). Not in the official code (DeDoDe trains on MegaDepth only);
// the homography analogue of its supervision.
//
// A sample (all randomness from the seed passed to Get):
//   1. photo `item % n` (decoded once and cached with its longest side <= cache_side);
//   2. view A = a random square-ish crop (side crop_min..crop_max of the photo's shorter
//      side) resized to width x height;
//   3. view B = A under a random homography about the image centre: rotation
//      (+-max_rotation_deg), zoom (min_scale..max_scale), translation (+-max_translation of
//      the side) and a perspective move of the corners (+-max_corner_shift of the side);
//      redrawn (up to 20 times, then shrunk) until B shows only photo pixels;
//   4. each view turned by its own uniform in-plane rotation in +-view_rotation_deg about
//      its centre (0 = off; 180 = any angle), and the v2 augmentation (quarter turns per
//      view, joint flip; train/augment.h), composed into both warps, so the images are
//      resampled once; crop, warp and rotations are redrawn until both views lie inside the
//      photo;
//   5. photometric changes per view: brightness, contrast, gamma, Gaussian blur, noise;
//   6. prior detections for the detector loss: OpenCV SIFT keypoints of each view kept only
//      where they are repeatable, i.e. a SIFT keypoint of the other view lies within
//      repeat_px of their warped position (the homography analogue of SfM-consistent
//      detections).
// Coordinates: pixel homographies act on continuous pixel coordinates (pixel i spans
// [i, i + 1), centre i + 0.5); H_A_to_B is the same map in normalised coordinates
// x_n = 2 x / W - 1 (what the official homog_transform consumes).
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "dedode/train/augment.h"
#include "dedode/train/pair_batch.h"

namespace dedode::train {

struct HomographyDatasetOptions {
  std::string photos_dir;         // folder of photos (jpg/png, recursive: io::ListPhotos); e.g. ../shared/datasets/photos/train
  std::string split = "train";    // "train": all but every test_every-th photo; "test": those; "all": every photo
  int test_every = 10;            // every N-th photo (sorted by path) forms the "test" split (held-out metric)
  int width = 256, height = 256;  // training resolution
  int cache_side = 640;           // decoded photos are cached with their longest side <= this
  double crop_min = 0.45, crop_max = 0.95;    // view A's crop side, fraction of the photo's shorter side
  double max_rotation_deg = 30;               // in-plane rotation of B (part of its homography)
  double view_rotation_deg = 0;               // extra rotation of each view, uniform in +-this (0..180)
  double min_scale = 0.75, max_scale = 1.35;  // zoom of B
  double max_translation = 0.08;              // translation of B, fraction of the side
  double max_corner_shift = 0.12;             // perspective: corner moves, fraction of the side
  double brightness = 0.12;                   // +- additive brightness (fraction of full scale)
  double contrast = 0.25;                     // contrast factor in [1 - c, 1 + c]
  double gamma = 0.25;                        // gamma exp(+-g)
  double blur_probability = 0.3;              // chance of a Gaussian blur per view
  double max_blur_sigma = 1.2;                // its sigma, uniform in (0.3, max) px
  double noise_std = 0.015;                   // Gaussian pixel noise (fraction of full scale)
  bool prior_detections = true;               // SIFT detections repeatable under the warp (for the detector loss)
  int64_t max_detections = 2000;              // detections per view (padded with -1)
  double repeat_px = 2.0;                     // repeatability radius for a SIFT keypoint to be kept
  AugmentOptions augment;                     // v2 quarter turns + flip (composed into the homography)

  void Check() const;
};

class HomographyDataset : public PairSource {
 public:
  explicit HomographyDataset(const HomographyDatasetOptions& options);
  int64_t size() const override { return int64_t(photos_.size()); }
  // A random permutation of the photos (repeated when n > size()).
  std::vector<int64_t> SampleItems(int64_t n, uint64_t seed) const override;
  PairBatch Get(int64_t item, uint64_t seed) const override;
  const std::vector<std::string>& photos() const { return photos_; }

 private:
  cv::Mat Photo(int64_t item) const;
  HomographyDatasetOptions options_;
  std::vector<std::string> photos_;
  mutable std::mutex mutex_;
  mutable std::vector<cv::Mat> cache_;
};

}  // namespace dedode::train
