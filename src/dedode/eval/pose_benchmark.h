// Relative-pose benchmark (MegaDepth-1500 protocol of the official
// DeDoDe/benchmarks/mega_pose_est_mnn.py): per pair, detect + describe both images at the
// inference size, dual-softmax match, keypoints to original pixels, shuffle, essential
// matrix with the original K, pose error = max(rotation, translation) angle, failed
// estimates count as 90 degrees; AUC at 5/10/20 degrees.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "dedode/eval/feature_cache.h"
#include "dedode/eval/pose_pairs.h"
#include "dedode/feature/extractor.h"
#include "dedode/feature/feature_matcher.h"
#include "dedode/geometry/pose.h"

namespace dedode::eval {

struct PoseBenchmarkOptions {
  std::string data_root;                         // image paths are relative to this
  geometry::RelativePoseOptions pose;            // official: 0.5 px, confidence 0.99999, RANSAC
  uint64_t seed = 0;                             // seed of the match shuffling (official: unseeded)
  int64_t max_pairs = 0;                         // evaluate only the first N pairs (0 = all)
  bool progress = true;                          // progress bar with ETA on stderr
  std::vector<double> thresholds = {5, 10, 20};  // AUC thresholds in degrees
  void Check() const;                            // throws std::invalid_argument naming the bad option
};

struct PairResult {
  std::string image0, image1;
  int64_t num_matches = 0;
  double rotation_deg = 90, translation_deg = 90, error_deg = 90;
  bool success = false;
};

struct PoseBenchmarkResult {
  std::vector<double> auc;  // one per threshold, in [0, 1]
  std::vector<double> thresholds;
  int64_t num_pairs = 0, num_failed = 0;
  double mean_matches = 0;
  double mean_extract_ms = 0;                  // per image actually computed (not cached)
  double mean_match_ms = 0, mean_pose_ms = 0;  // per pair
  int64_t images_computed = 0, images_cached = 0;
  std::vector<PairResult> pairs;
  int64_t num_listed = 0;  // pairs asked for (after max_pairs); num_pairs < num_listed when stopped
  bool stopped = false;    // a stop signal (util/interrupt.h) ended the run after the pair in flight:
                           // the numbers cover the first num_pairs pairs, the feature cache holds their images
};

// `matcher`: the official benchmark's is dual-softmax (normalised, inv_temp 20, threshold 0.01).
// Under a util::StopSignals guard a SIGINT / SIGTERM ends the run after the pair in flight.
PoseBenchmarkResult RunPoseBenchmark(const std::vector<PosePair>& pairs, feature::Extractor& extractor,
                                     const feature::FeatureMatcher& matcher, const FeatureCache& cache,
                                     const PoseBenchmarkOptions& options);

// The paper-style table (AUC@5/10/20 in percent, pairs, mean matches, timings).
std::string FormatPoseTable(const PoseBenchmarkResult& r, const std::string& method);
// JSON document of the result (summary + per-pair rows).
std::string PoseResultJson(const PoseBenchmarkResult& r, const std::string& method);

}  // namespace dedode::eval
