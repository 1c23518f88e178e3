// One interface over the matchers, for the commands and library users that match two
// images' features: dual-softmax (feature/matcher.h; descriptions only) or LightGlue
// (feature/lightglue_matcher.h; keypoints, descriptions and image sizes).
#pragma once

#include <c10/core/Device.h>

#include <memory>
#include <string>

#include "dedode/feature/extractor.h"
#include "dedode/feature/lightglue_matcher.h"
#include "dedode/feature/matcher.h"
#include "dedode/feature/pyramid_levels.h"

namespace dedode::feature {

enum class MatcherType { kDualSoftmax, kLightGlue };

// "dual-softmax" | "lightglue"; throws std::invalid_argument listing the choices.
MatcherType ParseMatcherType(const std::string& name);
const char* MatcherTypeName(MatcherType type);

struct FeatureMatcherOptions {
  MatcherType type = MatcherType::kDualSoftmax;  // which matcher runs
  MatcherOptions dual_softmax;                   // dual-softmax: inv_temp, threshold 0.01, normalise
  LightGlueOptions lightglue;                    // LightGlue: depth / width confidence, filter_threshold 0.1
  LevelSelectionOptions levels;                  // multi-scale features: the level pair's estimate (pyramid_levels.h)
  c10::Device device = c10::Device(c10::kCPU);   // where the matcher runs
  void Check() const;                            // throws std::invalid_argument naming the bad option
};

struct FeatureMatch {
  Matches matches;         // (K, 2) indices into a's and b's keypoints, sorted by i; probabilities = scores
  int64_t layers_run = 0;  // LightGlue: transformer layers that ran (adaptive depth); 0 for dual-softmax
  std::vector<LevelPairEstimate> levels;  // multi-scale features: the level pairs tried, the matched one first;
                                          // empty for single-scale features
};

// Throws std::invalid_argument naming `side` when the features hold a different number of
// keypoints and descriptions (a match index would then point past one of them).
void CheckRowsAgree(const ImageFeatures& features, const std::string& side);

class FeatureMatcher {
 public:
  // Dual-softmax (options.type must be kDualSoftmax).
  explicit FeatureMatcher(const FeatureMatcherOptions& options);
  // LightGlue on `net` (options.type must be kLightGlue).
  FeatureMatcher(const FeatureMatcherOptions& options, models::LightGlue net);
  // a, b: keypoints in original-image pixels (ImageFeatures' convention), descriptions and
  // the original sizes (LightGlue normalises the keypoints by them). Multi-scale features
  // (keypoint_scales set on either) match one level of each, chosen by EstimateLevelPair
  // with a dual-softmax count (pyramid_levels.h); indices refer to the full rows.
  FeatureMatch Match(const ImageFeatures& a, const ImageFeatures& b) const;
  MatcherType type() const { return options_.type; }
  // The description dimension the matcher needs: LightGlue's input_dim; 0 (any) for dual-softmax.
  int64_t input_dim() const { return lightglue_ ? lightglue_->config().input_dim : 0; }
  const FeatureMatcherOptions& options() const { return options_; }
  // "dual-softmax (inv_temp 20, threshold 0.01)" or the LightGlue summary with its options.
  std::string Summary() const;

 private:
  FeatureMatcherOptions options_;
  std::shared_ptr<const LightGlueMatcher> lightglue_;
};

}  // namespace dedode::feature
