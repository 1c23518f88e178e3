#include "dedode/feature/steered_feature_matcher.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <stdexcept>

#include "dedode/feature/test_lightglue_matcher.h"
#include "dedode/util/test_util.h"

namespace dedode::feature {
namespace {

// A's features and B = A's descriptions steered twice by C4 (B looks like A turned by 180
// degrees to the descriptor), keypoints on a grid.
std::pair<ImageFeatures, ImageFeatures> SteeredPair(const Steerer& c4) {
  at::manual_seed(4);
  ImageFeatures a;
  a.keypoints = at::rand({300, 2}) * 60;
  a.scores = at::ones({300});
  a.descriptions = at::randn({300, 16});
  a.width = a.height = 60;
  ImageFeatures b = a;
  b.descriptions = Steer(a.descriptions, c4, 2);
  b.keypoints = 60 - a.keypoints;
  return {a, b};
}

// Dual-softmax: MatchSteered is the steered matcher of the chosen mode, on the matcher's
// dual-softmax settings; max-sim reports no single power.
TEST(MatchSteered, DualSoftmaxIsTheSteeredMatcherOfTheMode) {
  const Steerer c4 = MakeSteerer("C4", 16);
  const auto [a, b] = SteeredPair(c4);  // (no lambda captures these: C++17)
  FeatureMatcherOptions fo;
  fo.dual_softmax.threshold = 0.05;
  const FeatureMatcher dual(fo);
  for (const SteerMode mode : {SteerMode::kMaxSimilarity, SteerMode::kMaxMatches, SteerMode::kSubset}) {
    SCOPED_TRACE(SteerModeName(mode));
    SteeringOptions so;
    so.mode = mode;
    so.subset_size = 200;  // subsets of A and B drawn independently: ~2/3 of each in common
    const SteeredFeatureMatch got = MatchSteered(dual, a, b, c4, so);
    SteeredMatcherOptions ref;
    ref.matcher = fo.dual_softmax;
    ref.mode = mode;
    ref.subset_size = 200;
    const SteeredMatches want = SteeredMatch(a.descriptions, b.descriptions, c4, ref);
    EXPECT_TRUE(at::equal(got.match.matches.indices, want.matches.indices));
    EXPECT_EQ(got.power, want.power);
    EXPECT_EQ(got.power, mode == SteerMode::kMaxSimilarity ? -1 : 2);
    EXPECT_EQ(got.match.matches.indices.size(0), 300);  // every point finds its steered copy
  }
  // Unsteered, the turned descriptions match (almost) nothing right.
  const Matches plain = dual.Match(a, b).matches;
  EXPECT_LT(plain.indices.select(1, 0).eq(plain.indices.select(1, 1)).sum().item<int64_t>(), 30);
  // The matcher's own dual-softmax settings are the ones used: at inverse temperature 1 the
  // probabilities spread over all 300 candidates and none passes the threshold.
  FeatureMatcherOptions cold = fo;
  cold.dual_softmax.inv_temperature = 1;
  EXPECT_EQ(MatchSteered(FeatureMatcher(cold), a, b, c4).match.matches.indices.size(0), 0);
}

// LightGlue: the turn estimate on subsets (kLightGlueTurnSubset unless given), then LightGlue
// on A turned by it, as SteeredLightGlueMatch; bad options are refused.
TEST(MatchSteered, LightGlueTurnsAFirstAndOptionsAreChecked) {
  const Steerer c4 = MakeSteerer("C4", 16);
  const std::pair<ImageFeatures, ImageFeatures> pair = SteeredPair(c4);
  const ImageFeatures& a = pair.first;
  const ImageFeatures& b = pair.second;  // references, not bindings: the lambdas below capture them
  const FeatureMatcher lg = test::TinyLightGlueMatcher(16, /*filter_threshold=*/0);
  const FeatureMatcherOptions& lo = lg.options();
  const SteeredFeatureMatch got = MatchSteered(lg, a, b, c4);
  EXPECT_EQ(got.power, 2);
  SteeredMatcherOptions estimate;
  estimate.matcher = lo.dual_softmax;
  estimate.mode = SteerMode::kSubset;
  estimate.subset_size = kLightGlueTurnSubset;
  const SteeredFeatureMatch want = SteeredLightGlueMatch(lg, a, b, c4, estimate);
  EXPECT_TRUE(at::equal(got.match.matches.indices, want.match.matches.indices));
  EXPECT_EQ(SteeringOptions().SubsetSizeFor(MatcherType::kLightGlue), kLightGlueTurnSubset);
  EXPECT_EQ(SteeringOptions().SubsetSizeFor(MatcherType::kDualSoftmax), 1000);
  SteeringOptions bad;
  bad.subset_size = -2;
  test::ExpectError<std::invalid_argument>([&] { MatchSteered(lg, a, b, c4, bad); }, {"--steer-subset", "-2"});
  ImageFeatures none = a;
  none.descriptions = at::Tensor();
  test::ExpectError<std::invalid_argument>([&] { MatchSteered(FeatureMatcher(FeatureMatcherOptions{}), none, b, c4); },
                                           {"missing descriptions"});
}

// Features whose keypoint and description counts differ are refused by both entries
// (before, the dual-softmax path matched the descriptions and the caller's lookup of the
// keypoints failed on an index past the end).
TEST(MatchSteered, KeypointAndDescriptionCountsMustAgree) {
  const Steerer c4 = MakeSteerer("C4", 16);
  const auto pair = SteeredPair(c4);
  const ImageFeatures a = pair.first;
  ImageFeatures b = pair.second;
  b.keypoints = b.keypoints.narrow(0, 0, 250);
  const FeatureMatcher dual{FeatureMatcherOptions{}};
  test::ExpectError<std::invalid_argument>([&] { dual.Match(a, b); },
                                           {"image B has 250 keypoints but 300 descriptions"});
  test::ExpectError<std::invalid_argument>([&] { MatchSteered(dual, a, b, c4); },
                                           {"image B has 250 keypoints but 300 descriptions"});
}

}  // namespace
}  // namespace dedode::feature
