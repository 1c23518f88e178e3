#include "dedode/feature/steered_lightglue.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <string>

#include "dedode/feature/test_lightglue_matcher.h"
#include "dedode/io/image.h"
#include "dedode/models/load_preset.h"
#include "dedode/test_paths.h"
#include "dedode/util/test_util.h"

namespace dedode::feature {
namespace {

ImageFeatures Square(int w, int h) {
  ImageFeatures f;
  f.keypoints = at::tensor({0.5f, 0.5f, float(w) - 0.5f, 0.5f, w / 2.0f, h / 2.0f}).view({3, 2});
  f.scores = at::ones({3});
  f.descriptions = at::randn({3, 16});
  f.width = w;
  f.height = h;
  return f;
}

TEST(SteeredLightGlue, TurnedFeaturesRotateAboutTheCentreCounterClockwise) {
  const Steerer c4 = MakeSteerer("C4", 16);
  const ImageFeatures a = Square(40, 20);
  // Power 0 changes nothing.
  const ImageFeatures same = TurnedFeatures(a, c4, 0);
  EXPECT_TRUE(at::equal(same.keypoints, a.keypoints));
  EXPECT_TRUE(at::equal(same.descriptions, a.descriptions));
  // A quarter turn counter-clockwise on screen (y down): the top-left corner (offset
  // (-19.5, -9.5) from the centre (20, 10)) goes to the bottom-left, offset (-9.5, 19.5);
  // the centre stays; descriptions are steered once.
  const ImageFeatures q = TurnedFeatures(a, c4, 1);
  const at::Tensor want = at::tensor({20 - 9.5f, 10 + 19.5f, 20 - 9.5f, 10 - 19.5f, 20.0f, 10.0f}).view({3, 2});
  EXPECT_TRUE(at::equal(q.keypoints, want)) << q.keypoints;
  EXPECT_TRUE(at::allclose(q.descriptions, Steer(a.descriptions, c4, 1)));
  EXPECT_EQ(q.width, 40);
  EXPECT_EQ(q.height, 20);
  // Eighth turns of SO2:8 compose: two of them are one quarter turn.
  const Steerer so2 = MakeSteerer("SO2:8", 16);
  EXPECT_LT((TurnedFeatures(a, so2, 2).keypoints - want).abs().max().item<float>(), 1e-4);
  test::ExpectError<std::invalid_argument>([&] { TurnedFeatures(a, c4, 4); }, {"power 4", "[0, 4)"});
  ImageFeatures bad = a;
  bad.keypoints = at::zeros({3});
  test::ExpectError<std::invalid_argument>([&] { TurnedFeatures(bad, c4, 1); }, {"(K, 2)"});
}

// The convention on real features: the bundled S (trained with SO2 Spread) on the demo
// image and on the same image turned a quarter counter-clockwise. The estimated power is
// the quarter turn (2 of SO2:8), and A's keypoints turned by it land on B's.
TEST(SteeredLightGlue, TheEstimatedTurnBringsAOntoB) {
  models::PresetOptions p;
  p.announce_fallback = false;
  ExtractorOptions o;
  o.size.width = o.size.height = 384;
  o.keypoints.num_keypoints = 1500;
  Extractor ex(models::LoadDetectorPreset("S", p), models::LoadDescriptorPreset("S", p), o);
  const cv::Mat bgr = cv::imread(std::string(DEDODE_SOURCE_DIR) + "/examples/data/im_A.jpg");
  ASSERT_FALSE(bgr.empty());
  cv::Mat rgb, turned;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  cv::rotate(rgb, turned, cv::ROTATE_90_COUNTERCLOCKWISE);
  const ImageFeatures a = ex.Extract(io::PrepareImage(rgb, o.size));
  const ImageFeatures b = ex.Extract(io::PrepareImage(turned, o.size));
  const Steerer so2 = MakeSteerer(DefaultSteererSpec("S"), ex.descriptor_dim());
  const int power = EstimateSteerPower(a.descriptions, b.descriptions, so2);
  EXPECT_EQ(power, 2);
  // Matches of the steered dual-softmax: A's turned keypoints, relative to A's centre,
  // against B's, relative to B's (B is A's size transposed).
  const ImageFeatures t = TurnedFeatures(a, so2, power);
  SteeredMatcherOptions so;
  so.mode = SteerMode::kSubset;
  const Matches m = SteeredMatch(a.descriptions, b.descriptions, so2, so).matches;
  ASSERT_GT(m.indices.size(0), 100);
  const at::Tensor ca = at::tensor({a.width / 2.0f, a.height / 2.0f}),
                   cb = at::tensor({b.width / 2.0f, b.height / 2.0f});
  const at::Tensor pa = t.keypoints.index_select(0, m.indices.select(1, 0)) - ca;
  const at::Tensor pb = b.keypoints.index_select(0, m.indices.select(1, 1)) - cb;
  const double median = (pa - pb).norm(2, 1).median().item<double>();
  std::cout << "[steered lightglue] power " << power << ", " << m.indices.size(0)
            << " matches, median distance of turned A to B " << median << " px\n";
  EXPECT_LT(median, 3.0);
}

TEST(SteeredLightGlue, NeedsALightGlueMatcherAndHandlesEmptySides) {
  const Steerer c4 = MakeSteerer("C4", 16);
  const ImageFeatures a = Square(40, 20);
  const FeatureMatcher dual(FeatureMatcherOptions{});
  test::ExpectError<std::invalid_argument>([&] { SteeredLightGlueMatch(dual, a, a, c4); }, {"not LightGlue"});
  const FeatureMatcher lg = test::TinyLightGlueMatcher(16);
  ImageFeatures empty = a;
  empty.keypoints = at::zeros({0, 2});
  empty.scores = at::zeros({0});
  empty.descriptions = at::zeros({0, 16});
  const SteeredFeatureMatch r = SteeredLightGlueMatch(lg, empty, a, c4);
  EXPECT_EQ(r.power, 0);
  EXPECT_EQ(r.match.matches.indices.size(0), 0);
  const SteeredFeatureMatch s = SteeredLightGlueMatch(lg, a, a, c4);
  EXPECT_GE(s.power, 0);
  EXPECT_LT(s.power, 4);
}

}  // namespace
}  // namespace dedode::feature
