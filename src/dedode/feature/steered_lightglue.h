// LightGlue on rotated pairs with a rotation steerer (steerer.h). LightGlue's positional
// encoding and the descriptions of a steerable descriptor both change when an image turns,
// and LightGlue is trained on roughly upright pairs. So, before LightGlue runs:
//   1. the relative rotation is estimated as the steerer's subset matcher does
//      (EstimateSteerPower: the power with the most mutual dual-softmax matches on random
//      subsets), a multiple of 2 pi / order;
//   2. A's descriptions are steered by that power and A's keypoints are turned by the same
//      angle about A's centre, so A looks as if it had been photographed turned like B;
//   3. LightGlue matches the turned A to B; the indices refer to the original keypoints.
// The residual rotation is at most pi / order (22.5 degrees for SO2:8), inside the rotations
// that LightGlue saw in training. This is our composition (the official rotation_steerers
// code steers dual-softmax matchers only).
#pragma once

#include "dedode/feature/feature_matcher.h"
#include "dedode/feature/steered_matcher.h"
#include "dedode/feature/steerer.h"

namespace dedode::feature {

// Keypoints per image for LightGlue's turn estimate by default: 4000 of 10k (the steered
// dual-softmax subset matcher's 1000 mis-estimated 3 of 48 turned held-out pairs with the
// bundled S; 4000 none, docs/MODEL.md). Costs order x 4000^2 similarities (~0.2 s on 2 cores).
inline constexpr int kLightGlueTurnSubset = 4000;

struct SteeredFeatureMatch {
  FeatureMatch match;  // indices into a's and b's keypoints
  int power = 0;       // A was turned by 2 pi power / order counter-clockwise on screen (-1: max-sim, MatchSteered)
};

// `a` turned counter-clockwise on screen by 2 pi power / order: descriptions steered
// `power` times; keypoints rotated about the image centre (width / 2, height / 2 in the
// ImageFeatures convention) as (x, y) -> c + R (p - c), R = [[cos t, sin t], [-sin t, cos t]]
// (y down); size and scores unchanged (LightGlue normalises by max(width, height) / 2
// about the centre, so the turned keypoints stay within sqrt(2) of it).
ImageFeatures TurnedFeatures(const ImageFeatures& a, const Steerer& steerer, int power);

// Steps 1-3 above; `matcher` must be a LightGlue FeatureMatcher and `estimate` the subset
// options of step 1 (its dual-softmax settings, subset_size and seed).
SteeredFeatureMatch SteeredLightGlueMatch(const FeatureMatcher& matcher, const ImageFeatures& a, const ImageFeatures& b,
                                          const Steerer& steerer, const SteeredMatcherOptions& estimate = {});

}  // namespace dedode::feature
