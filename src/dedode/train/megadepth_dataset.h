// MegaDepth-layout pair dataset for detector training (official DeDoDe/datasets/megadepth.py,
// MegadepthBuilder + MegadepthScene, and experiments/dedode_detector.py):
//   <root>/prep_scene_info/<scene>.npy                 DKM scene info (pickled dict: image_paths,
//                                                      depth_paths, intrinsics, poses, pairs, overlaps)
//   <root>/prep_scene_info/detections/detections_<scene>.npy   prior detections (dict image
//                                                      index -> float32 (n, 3) x, y, point3D id;
//                                                      `dedode prep-detections` writes them)
//   <root>/<image_paths[i]>, <root>/<depth_paths[i]>   images and depth .h5 (dataset "depth")
// Pairs: for each min overlap in `min_overlaps` the pairs with min < overlap < max (strict,
// as official) form one copy; copies are concatenated (official: (0.01, 1) and (0.35, 1)).
// Each pair has weight n_scene^-alpha (n_scene = pairs of its scene copy; alpha 0.75), and a
// chunk of pairs is drawn by weight without replacement (WeightedRandomSampler).
// A sample: images resized to width x height (PIL bicubic) and ImageNet-normalised, depth
// resized bilinearly (align_corners=False), K scaled to the new size, detections scaled;
// then a random integer shift of up to `shake` px per image (image, depth, K, detections;
// uncovered pixels 0) and the v2 augmentation (train/augment.h).
// All randomness of a sample comes from the seed passed to Get, so a run is reproducible
// and resumable from its step number alone.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "dedode/train/augment.h"
#include "dedode/train/pair_batch.h"

namespace dedode::train {

struct MegaDepthDatasetOptions {
  std::string data_root;            // folder holding prep_scene_info/ and the data
  std::string split = "train";      // "train": all but test_scenes; "test": test_scenes; "custom": scenes
  std::vector<std::string> scenes;  // scene names for split "custom" (e.g. "0001")
  std::vector<std::string> test_scenes = {"0015", "0022"};  // held out (official train_loftr split)
  bool ignore_loftr_scenes = true;                          // skip the scenes LoFTR ignores (official default)
  bool ignore_imc21_scenes = true;                          // skip the IMC 2021 scenes (official default)
  std::vector<double> min_overlaps = {0.01, 0.35};          // one copy of the pairs per minimum overlap
  double max_overlap = 1.0;                                 // pairs need overlap < this
  int64_t max_pairs_per_scene = 100000;                     // official cap per scene copy (random subset)
  double scene_weight_alpha = 0.75;                         // pair weight n_scene^-alpha
  int width = 512, height = 512;                            // training resolution
  int shake = 32;                                           // max random shift in px (0 = off)
  int64_t max_detections = 10000;                           // prior detections kept per image (first ones)
  bool prior_detections = true;                             // read detections_<scene>.npy (required when true)
  std::string detections_dir;                               // default <root>/prep_scene_info/detections
  AugmentOptions augment;                                   // v2 rotations and flip
  uint64_t seed = 0;                                        // seeds the per-scene pair subsets

  void Check() const;
};

class MegaDepthDataset : public PairSource {
 public:
  explicit MegaDepthDataset(const MegaDepthDatasetOptions& options);
  int64_t size() const override { return int64_t(items_.size()); }
  const std::vector<std::string>& scene_names() const { return scene_names_; }
  // Sampling weight of each item (n_scene^-alpha).
  const std::vector<double>& weights() const { return weights_; }
  // `n` distinct items drawn by weight without replacement (n > size() draws all).
  std::vector<int64_t> SampleItems(int64_t n, uint64_t seed) const override;
  // One pair as a batch of one; shake and augmentation are drawn from `seed`.
  PairBatch Get(int64_t item, uint64_t seed) const override;

 private:
  struct Scene {
    std::string name;
    std::vector<std::string> image_paths, depth_paths;  // relative to data_root ("" = none)
    std::vector<double> K, T;                           // 9 / 16 doubles per image
    std::vector<std::vector<float>> detections;         // x, y per point, per image
  };
  struct Item {
    int scene;
    int64_t i, j;
  };
  MegaDepthDatasetOptions options_;
  std::vector<Scene> scenes_;
  std::vector<std::string> scene_names_;
  std::vector<Item> items_;
  std::vector<double> weights_;
};

}  // namespace dedode::train
