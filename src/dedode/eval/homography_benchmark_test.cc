#include "dedode/eval/homography_benchmark.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgcodecs.hpp>

#include <iostream>

#include "dedode/io/image.h"
#include "dedode/io/image_list.h"
#include "dedode/util/test_util.h"

namespace dedode::eval {
namespace {

TEST(HomographyBenchmarkShared, SiftBaselineOnGraf) {
  DEDODE_REQUIRE_SHARED("fixtures/homography");
  HomographyPair p;
  p.name = "graf1-3";
  p.image0 = io::ReadImageRgb(test::Shared("fixtures/homography/graf1.png"));
  p.image1 = io::ReadImageRgb(test::Shared("fixtures/homography/graf3.png"));
  p.H = ReadHomography(test::Shared("fixtures/homography/H1to3p.xml"));
  auto sift = MakeSiftMethod();
  const HomographyMethodResult r = RunHomographyBenchmark({p}, *sift);
  std::cout << "[homography] SIFT graf1->3: corner error " << r.corner_errors[0] << " px, MMA@3 " << r.mma[1]
            << ", matches " << r.mean_matches << ", repeatability " << r.repeatability << "\n";
  EXPECT_LT(r.corner_errors[0], 5.0);
  EXPECT_GT(r.mma[1], 0.5);
  EXPECT_GT(r.repeatability, 0.2);
  EXPECT_GT(r.mean_matches, 100);
}

TEST(HomographyBenchmarkShared, SyntheticPairsAreConsistentAndDeterministic) {
  DEDODE_REQUIRE_SHARED("datasets/photos/heldout/kodak");
  const auto photos = io::ListPhotos(test::Shared("datasets/photos/heldout/kodak"));
  ASSERT_GE(photos.size(), 3u);
  const auto a = SyntheticHomographyPairs(photos, 3, 42);
  const auto b = SyntheticHomographyPairs(photos, 3, 42);
  ASSERT_EQ(a.size(), 3u);
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].H, b[i].H);
    EXPECT_EQ(cv::norm(a[i].image1, b[i].image1, cv::NORM_INF), 0.0);
    EXPECT_EQ(std::max(a[i].image0.cols, a[i].image0.rows), 640);
  }
  EXPECT_NE(SyntheticHomographyPairs(photos, 1, 43)[0].H, a[0].H);
  // SIFT recovers the generated homographies well: the warp is what we say it is.
  auto sift = MakeSiftMethod();
  const HomographyMethodResult r = RunHomographyBenchmark(a, *sift);
  EXPECT_GE(r.h_accuracy[2], 2.0 / 3) << FormatHomographyTable({r}, {});
  EXPECT_GT(r.mma[1], 0.5);
}

// Rotation benchmark: pairs rotated by 0-360 degrees (square crops) keep their homography exact.
TEST(HomographyBenchmarkShared, FullRotationPairsCoverTheCircle) {
  DEDODE_REQUIRE_SHARED("datasets/photos/heldout/kodak");
  const auto photos = io::ListPhotos(test::Shared("datasets/photos/heldout/kodak"));
  SyntheticPairOptions o;
  o.full_rotation = true;
  o.max_side = 320;
  const auto pairs = SyntheticHomographyPairs(photos, 6, 5, o);
  double lo = 360, hi = 0;
  for (const auto& p : pairs) {
    EXPECT_EQ(p.image0.cols, p.image0.rows);
    EXPECT_GE(p.rotation_deg, 0);
    EXPECT_LT(p.rotation_deg, 360);
    lo = std::min(lo, p.rotation_deg);
    hi = std::max(hi, p.rotation_deg);
    // H's in-plane angle (of its linear part, up to the perspective jitter) is the drawn one.
    const double angle = std::atan2(-p.H(1, 0), p.H(0, 0)) * 180 / M_PI;
    const double diff = std::remainder(angle - p.rotation_deg, 360.0);
    EXPECT_LT(std::abs(diff), 35) << p.rotation_deg << " vs " << angle;
  }
  EXPECT_GT(hi - lo, 90);  // six draws spread over the circle
  // SIFT is rotation invariant: it recovers them.
  auto sift = MakeSiftMethod();
  EXPECT_GE(RunHomographyBenchmark(pairs, *sift).h_accuracy[2], 0.5);
}

TEST(HomographyBenchmark, ReadsTextAndRejectsBadHomographies) {
  const std::string dir = test::TempDir();
  test::WriteBytes(dir + "/H.txt", "1 0 2\n0 1 3\n0 0 1\n");
  const cv::Matx33d H = ReadHomography(dir + "/H.txt");
  EXPECT_EQ(H(0, 2), 2);
  EXPECT_EQ(H(1, 2), 3);
  test::WriteBytes(dir + "/bad.txt", "1 0 2\n0 1\n");
  EXPECT_THROW(ReadHomography(dir + "/bad.txt"), std::runtime_error);
  test::WriteBytes(dir + "/zero.txt", "0 0 0 0 0 0 0 0 0");
  EXPECT_THROW(ReadHomography(dir + "/zero.txt"), std::runtime_error);
  EXPECT_THROW(ReadHomography(dir + "/missing.xml"), std::runtime_error);
}

}  // namespace
}  // namespace dedode::eval
