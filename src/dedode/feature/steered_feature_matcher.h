// Either FeatureMatcher (feature_matcher.h) with a rotation steerer (steerer.h): the step
// `dedode match`, `match-pairs` and `sfm` share. Dual-softmax runs the official steered
// matchers (steered_matcher.h: max-sim, max-matches, subset); LightGlue first estimates the
// turn on subsets and matches A turned by it (steered_lightglue.h).
#pragma once

#include <cstdint>
#include <string>

#include "dedode/feature/feature_matcher.h"
#include "dedode/feature/steered_lightglue.h"
#include "dedode/feature/steered_matcher.h"
#include "dedode/feature/steerer.h"

namespace dedode::feature {

struct SteeringOptions {
  SteerMode mode = SteerMode::kMaxSimilarity;  // dual-softmax: how the rotations are searched (LightGlue: turn estimate)
  int subset_size = 0;  // keypoints per image for a turn estimate (0: 1000 for dual-softmax, kLightGlueTurnSubset for LightGlue)
  uint64_t seed = 0;    // the subsets' random draw (deterministic per seed)
  void Check() const;   // throws std::invalid_argument naming the bad option
  // The subset size in effect for `type`.
  int SubsetSizeFor(MatcherType type) const;
  // How `type` is steered, for messages: "turn estimated on subsets of 4000" (LightGlue) or
  // the dual-softmax mode ("max-sim").
  std::string Summary(MatcherType type) const;
};

// Steered max-sim dual-softmax as a level pair's estimate (pyramid_levels.h): a turned pair
// still finds its pyramid levels.
LevelMatcher SteeredLevelMatcher(const Steerer& steerer, const MatcherOptions& matcher,
                                 c10::Device device = c10::Device(c10::kCPU));

// `matcher` on a and b with `steerer`. Multi-scale features (keypoint_scales) first pick
// their level pair with SteeredLevelMatcher, then match those levels; the indices refer to
// the full rows. The result's power is the turn applied to A
// (2 pi power / order counter-clockwise on screen) or -1 for max-sim (each match takes its
// own best power); the indices refer to a's and b's keypoints.
SteeredFeatureMatch MatchSteered(const FeatureMatcher& matcher, const ImageFeatures& a, const ImageFeatures& b,
                                 const Steerer& steerer, const SteeringOptions& options = {});

}  // namespace dedode::feature
