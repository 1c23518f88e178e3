#include "dedode/feature/pyramid_levels.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include <cmath>
#include <stdexcept>
#include <vector>

#include "dedode/feature/feature_matcher.h"
#include "dedode/models/load_preset.h"
#include "dedode/util/test_util.h"

namespace dedode::feature {
namespace {

at::Tensor Unit(const at::Tensor& x) { return x / x.norm(2, 1, true); }

// Features of `levels` levels of n rows each (scales 1, 0.5, 0.25, ...) from descriptions.
ImageFeatures Pyramid(const std::vector<at::Tensor>& descriptions) {
  ImageFeatures f;
  f.width = f.height = 100;
  std::vector<at::Tensor> scales;
  double s = 1;
  for (const at::Tensor& d : descriptions) {
    scales.push_back(at::full({d.size(0)}, float(s)));
    s /= 2;
  }
  f.descriptions = at::cat(descriptions);
  f.keypoints = at::rand({f.descriptions.size(0), 2}) * 100;
  f.scores = at::ones({f.descriptions.size(0)});
  f.keypoint_scales = at::cat(scales);
  return f;
}

TEST(PyramidLevels, GroupsRowsByLevelAndChecksThem) {
  at::manual_seed(1);
  ImageFeatures f = Pyramid({at::randn({4, 8}), at::randn({3, 8})});
  const std::vector<PyramidLevel> l = PyramidLevels(f);
  ASSERT_EQ(l.size(), 2u);
  EXPECT_EQ(l[0].scale, 1.0);
  EXPECT_EQ(l[1].scale, 0.5);
  EXPECT_TRUE(at::equal(l[1].rows, at::arange(4, 7, at::kLong)));
  EXPECT_TRUE(at::equal(LevelRows(f, 0.5), l[1].rows));
  test::ExpectError<std::invalid_argument>([&] { LevelRows(f, 0.25); }, {"no pyramid level of scale 0.25"});
  const ImageFeatures sub = SelectRows(f, l[1].rows);
  EXPECT_FALSE(sub.keypoint_scales.defined());
  EXPECT_TRUE(at::equal(sub.descriptions, f.descriptions.narrow(0, 4, 3)));
  ImageFeatures single = f;
  single.keypoint_scales = at::Tensor();
  EXPECT_EQ(PyramidLevels(single).size(), 1u);
  EXPECT_FALSE(IsPyramidPair(single, single));
  EXPECT_TRUE(IsPyramidPair(single, f));
  ImageFeatures one_level = f;  // keypoint_scales all equal (a one-scale pyramid): not a pyramid pair
  one_level.keypoint_scales = at::full({7}, 0.5f);
  EXPECT_FALSE(IsPyramidPair(one_level, single));
  one_level.keypoint_scales[3] = std::nanf("");  // counts as a second level, so PyramidLevels reports it
  EXPECT_TRUE(IsPyramidPair(one_level, single));
  test::ExpectError<std::invalid_argument>([&] { PyramidLevels(one_level); }, {"positive and finite"});
  one_level.keypoint_scales = at::zeros({7});  // one level, but not a scale
  test::ExpectError<std::invalid_argument>([&] { IsPyramidPair(single, one_level); }, {"positive and finite"});
  one_level.keypoint_scales = at::ones({6});
  test::ExpectError<std::invalid_argument>([&] { IsPyramidPair(single, one_level); }, {"keypoint_scales must be (7,)"});
  f.keypoint_scales = at::ones({5});
  test::ExpectError<std::invalid_argument>([&] { PyramidLevels(f); }, {"keypoint_scales must be (7,)", "[5]"});
  f.keypoint_scales = at::full({7}, -1.0f);
  test::ExpectError<std::invalid_argument>([&] { PyramidLevels(f); }, {"positive and finite"});
}

// A's level 1 shows what B's level 0.5 shows (B zoomed in 2x): the estimate picks that pair
// and the matcher returns its matches in the full rows; where the first levels agree, the
// result is single-scale matching of the first levels, exactly.
TEST(PyramidLevels, TheMatcherMatchesTheLevelPairWithTheMostMatches) {
  at::manual_seed(2);
  const int64_t n = 60, d = 32;
  const at::Tensor points = Unit(at::randn({n, d}));
  const at::Tensor perm = at::randperm(n);
  const ImageFeatures a = Pyramid({points, Unit(at::randn({n, d}))});
  const ImageFeatures b =
      Pyramid({Unit(at::randn({n, d})), Unit(points.index_select(0, perm) + 0.02 * at::randn({n, d}))});
  LevelSelectionOptions mutual_only;
  mutual_only.verify_px = 0;  // random keypoints: no geometry to check
  const std::vector<LevelPairEstimate> ranked =
      EstimateLevelPair(a, b, DualSoftmaxLevelMatcher(MatcherOptions()), mutual_only);
  ASSERT_EQ(ranked.size(), 3u);  // (1, 1), (1, 0.5), (0.5, 1)
  EXPECT_EQ(ranked[0].scale_a, 1.0);
  EXPECT_EQ(ranked[0].scale_b, 0.5);
  EXPECT_EQ(ranked[0].mutual, n);
  EXPECT_EQ(ranked[0].verified, n);
  EXPECT_LT(ranked[1].mutual, ranked[0].mutual);  // random rows also pair up mutually, fewer
  FeatureMatcherOptions o;
  o.levels = mutual_only;
  const FeatureMatcher matcher(o);
  const FeatureMatch m = matcher.Match(a, b);
  ASSERT_EQ(m.levels.size(), 3u);
  ASSERT_EQ(m.matches.indices.size(0), n);
  const auto ij = m.matches.indices.accessor<int64_t, 2>();
  for (int64_t k = 0; k < n; ++k) {
    EXPECT_LT(ij[k][0], n);                                   // A's level 1
    ASSERT_GE(ij[k][1], n);                                   // B's level 0.5
    EXPECT_EQ(perm[ij[k][1] - n].item<int64_t>(), ij[k][0]);  // its own point
  }
  // Both first levels sharing the points: exactly the single-scale match of those rows.
  const ImageFeatures c = Pyramid({points.index_select(0, perm), Unit(at::randn({n, d}))});
  const FeatureMatch same = matcher.Match(a, c);
  ASSERT_FALSE(same.levels.empty());
  EXPECT_EQ(same.levels[0].scale_a, 1.0);
  EXPECT_EQ(same.levels[0].scale_b, 1.0);
  const Matches plain = DualSoftmaxMatch(points, points.index_select(0, perm));
  EXPECT_TRUE(at::equal(same.matches.indices, plain.indices));
  EXPECT_TRUE(at::equal(same.matches.probabilities, plain.probabilities));
}

// The anchor is the level nearest to scale 1 wherever it lies in the rows, so the order of
// `scales` does not decide which pairs are tried; more than 8 levels are refused.
TEST(PyramidLevels, AnchorsOnTheLevelNearestToOneAndBoundsTheLevels) {
  at::manual_seed(4);
  const int64_t n = 40, d = 16;
  const at::Tensor points = Unit(at::randn({n, d}));
  ImageFeatures a = Pyramid({Unit(at::randn({n, d})), points});             // rows: level 1, then 0.5 ...
  a.keypoint_scales = at::cat({at::full({n}, 0.5f), at::full({n}, 1.0f)});  // ... relabelled: 0.5 first, then 1
  const ImageFeatures b = Pyramid({points});
  LevelSelectionOptions mutual_only;
  mutual_only.verify_px = 0;
  const std::vector<LevelPairEstimate> ranked =
      EstimateLevelPair(a, b, DualSoftmaxLevelMatcher(MatcherOptions()), mutual_only);
  ASSERT_EQ(ranked.size(), 2u);  // (1, 1) and (0.5, 1)
  EXPECT_EQ(ranked[0].scale_a, 1.0);
  EXPECT_EQ(ranked[0].scale_b, 1.0);
  EXPECT_EQ(ranked[0].mutual, n);
  ImageFeatures many = Pyramid({at::randn({9, d})});
  many.keypoint_scales = at::arange(1, 10, at::kFloat) / 10;
  test::ExpectError<std::invalid_argument>([&] { PyramidLevels(many); }, {"more than 8 distinct values"});
  LevelSelectionOptions bad;
  bad.subset_size = 0;
  test::ExpectError<std::invalid_argument>([&] { bad.Check(); }, {"--level-subset", "got 0"});
}

// The bundled S on a real photo and its 2x zoom (the centre half, enlarged): single-scale
// matching fails, the pyramid's level pair (A x1, B x0.5) matches it.
TEST(PyramidLevelsShared, ThePyramidMatchesATwoTimesZoom) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  const cv::Mat a = io::ReadImageRgb(test::Reference("im_A.jpg"));
  const cv::Rect centre(a.cols / 4, a.rows / 4, a.cols / 2, a.rows / 2);
  cv::Mat b;
  cv::resize(a(centre), b, a.size(), 0, 0, cv::INTER_CUBIC);
  models::PresetOptions p;
  p.announce_fallback = false;
  const auto extract = [&](const cv::Mat& rgb, std::vector<double> scales) {
    ExtractorOptions o;
    o.size.width = o.size.height = 256;
    o.keypoints.num_keypoints = 1000;
    o.scales = std::move(scales);
    Extractor ex(models::LoadDetectorPreset("S", p), models::LoadDescriptorPreset("S", p), o);
    return ex.Extract(io::PrepareImage(rgb, o.size));
  };
  // Right: within 4 px (of the original image) of x_b = 2 x_a - (W / 2, H / 2).
  const auto right = [&](const ImageFeatures& fa, const ImageFeatures& fb, const Matches& m) {
    const at::Tensor pa = fa.keypoints.index_select(0, m.indices.select(1, 0));
    const at::Tensor pb = fb.keypoints.index_select(0, m.indices.select(1, 1));
    const at::Tensor offset = at::tensor({float(centre.x), float(centre.y)});
    return ((pb - 2 * (pa - offset)).norm(2, 1) < 4).sum().item<int64_t>();
  };
  const FeatureMatcher matcher{FeatureMatcherOptions()};
  const ImageFeatures sa = extract(a, {1}), sb = extract(b, {1});
  const int64_t single = right(sa, sb, matcher.Match(sa, sb).matches);
  const ImageFeatures pa = extract(a, {1, 0.71, 0.5}), pb = extract(b, {1, 0.71, 0.5});
  const FeatureMatch m = matcher.Match(pa, pb);
  ASSERT_FALSE(m.levels.empty());
  EXPECT_EQ(m.levels[0].scale_a, 1.0);
  EXPECT_EQ(m.levels[0].scale_b, 0.5);
  const int64_t pyramid = right(pa, pb, m.matches);
  EXPECT_GT(pyramid, 2 * single + 50) << "single-scale " << single << ", pyramid " << pyramid;
  std::cout << "right matches: single-scale " << single << ", pyramid " << pyramid << "\n";
}

}  // namespace
}  // namespace dedode::feature
