// Matching listed image pairs from a features.h5 into a matches.h5 (hloc layouts,
// features_h5.h and matches_h5.h) with a feature::FeatureMatcher (dual-softmax or
// LightGlue, which also reads the keypoints and image sizes), optionally steered for
// rotated images (feature/steered_feature_matcher.h); resumable and crash-safe like
// ExtractFolder (h5_parts.h: pairs already in the output, in either order, are skipped).
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "dedode/feature/feature_matcher.h"
#include "dedode/feature/steered_feature_matcher.h"
#include "dedode/interop/pairs.h"

namespace dedode::interop {

struct PairMatchingOptions {
  bool as_half = false;        // matching_scores0 as float16 (hloc's dtype)
  int commit_every = 256;      // pairs per committed part file
  double commit_seconds = 60;  // also commit when the open part is older than this
  int64_t cache_mb = 1024;     // features kept in memory between pairs
  std::string steerer;         // rotation steerer spec (feature/steerer.h: C4, SO2[:k], FILE[:k]); "" = unsteered
  feature::SteeringOptions steering;  // steered matching: dual-softmax mode, turn-estimate subset, seed
  void Check() const;                 // throws std::invalid_argument naming the bad option
};

struct PairMatchingProgress {
  int64_t done = 0, total = 0;  // pairs matched in this run, and to do
  double elapsed_s = 0;
  int64_t matches = 0;  // of the pair just finished
};

struct PairMatchingReport {
  int64_t pairs = 0;          // pairs given (a repeated pair, in either order, counts once)
  int64_t skipped = 0;        // already in the output
  int64_t matched = 0;        // matched in this run
  int64_t total_matches = 0;  // matches written in this run
  double seconds = 0;
  bool stopped = false;  // a stop signal (util/interrupt.h) ended the run early: what was matched is
                         // committed in OUTPUT.parts, and the next run with the same OUTPUT resumes it
};

// Throws before matching anything when an image of `pairs` is not in `features_path`
// (the message lists the first missing names), or when the images come from different
// descriptors: descriptions of different dimensions, or different recorded steerers
// (features_h5.h; images recording none, as hloc's, are compared by dimension only), or
// when a pair names one image twice (std::invalid_argument). A pair repeated, in either
// order, is matched once.
PairMatchingReport MatchPairs(const std::string& features_path, const std::vector<ImagePair>& pairs,
                              const std::string& output, const feature::FeatureMatcher& matcher,
                              const PairMatchingOptions& options = {},
                              const std::function<void(const PairMatchingProgress&)>& progress = {});

}  // namespace dedode::interop
