#include "dedode/geometry/pose.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>

#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include "dedode/geometry/pixel_convention.h"
#include "dedode/io/npy.h"
#include "dedode/util/test_util.h"

namespace dedode::geometry {
namespace {

TEST(PoseShared, AucMatchesOfficialPoseAuc) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  const at::Tensor e = io::ReadNpy(test::Reference("pose_errors.npy"));
  const at::Tensor ref = io::ReadNpy(test::Reference("pose_auc_5_10_20.npy"));
  std::vector<double> errors(e.data_ptr<double>(), e.data_ptr<double>() + e.numel());
  const std::vector<double> auc = PoseAuc(errors, {5, 10, 20});
  ASSERT_EQ(auc.size(), 3u);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(auc[i], ref[i].item<double>(), 1e-9) << i;
  // Edge cases: all perfect -> 1; all failed (90) -> 0.
  EXPECT_NEAR(PoseAuc({0, 0, 0}, {5})[0], 1.0, 1e-12);
  EXPECT_NEAR(PoseAuc({90, 90}, {5, 20})[1], 0.0, 1e-12);
}

// A threshold <= 0 or NaN used to read recall[-1] (out of bounds) and divide by zero.
TEST(Pose, AucRefusesBadThresholdsAndNaNErrors) {
  for (const double t : {0.0, -5.0, double(NAN), double(INFINITY)})
    test::ExpectError<std::invalid_argument>([&] { PoseAuc({1.0, 2.0}, {t}); }, {"PoseAuc: thresholds must be"});
  test::ExpectError<std::invalid_argument>([] { PoseAuc({1.0, double(NAN)}, {5}); }, {"PoseAuc: an error is NaN"});
  // A failed estimate (inf) counts as a miss, and no errors at all give 0.
  EXPECT_NEAR(PoseAuc({0.0, double(INFINITY)}, {5})[0], 0.5, 1e-12);
  EXPECT_NEAR(PoseAuc({}, {5})[0], 0.0, 1e-12);
}

TEST(PixelConvention, PointsOfKeepsTheCoordinatesAndChecksTheShape) {
  const at::Tensor k = at::tensor({0.5f, 1.25f, 3.0f, -2.0f}).view({2, 2});
  const std::vector<cv::Point2d> p = PointsOf(k);
  ASSERT_EQ(p.size(), 2u);
  EXPECT_EQ(p[0], cv::Point2d(0.5, 1.25));
  EXPECT_EQ(p[1], cv::Point2d(3.0, -2.0));
  EXPECT_EQ(PointsOf(k.t().contiguous().t()), p);  // any layout
  EXPECT_TRUE(PointsOf(at::empty({0, 2})).empty());
  EXPECT_THROW(PointsOf(at::zeros({3})), std::invalid_argument);
  EXPECT_THROW(PointsOf(at::zeros({3, 3})), std::invalid_argument);
}

TEST(Pose, ErrorsFoldTranslationAndMeasureRotation) {
  const cv::Matx33d I = cv::Matx33d::eye();
  cv::Matx33d R;
  cv::Rodrigues(cv::Vec3d(0, 0, 10 * M_PI / 180), R);
  const PoseError e = ComputePoseError(I, {1, 0, 0}, R, {-1, 0, 0});
  EXPECT_NEAR(e.rotation_deg, 10, 1e-9);
  EXPECT_NEAR(e.translation_deg, 0, 1e-6);  // opposite direction folds to 0
  const PoseError f = ComputePoseError(I, {1, 0, 0}, I, {0, 1, 0});
  EXPECT_NEAR(f.translation_deg, 90, 1e-9);
  EXPECT_NEAR(f.max_deg(), 90, 1e-9);
}

// Points on a random 3D cloud seen by two cameras, with pixel noise.
struct Scene {
  std::vector<cv::Point2d> p0, p1;
  cv::Matx33d K0, K1, R;
  cv::Vec3d t;
};

Scene MakeScene(int n, double noise_px, double outliers, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  std::normal_distribution<double> g(0, noise_px);
  Scene s;
  s.K0 = cv::Matx33d(800, 0, 320, 0, 810, 240, 0, 0, 1);
  s.K1 = cv::Matx33d(700, 0, 300, 0, 700, 250, 0, 0, 1);
  cv::Rodrigues(cv::Vec3d(0.05, -0.2, 0.03), s.R);
  s.t = cv::Vec3d(1, 0.1, 0.2);
  for (int i = 0; i < n; ++i) {
    const cv::Vec3d X(3.5 * u(rng), 2.5 * u(rng), 7 + 3 * u(rng));
    const cv::Vec3d Y = s.R * X + s.t;
    const cv::Vec3d a = s.K0 * X, b = s.K1 * Y;
    cv::Point2d pa(a[0] / a[2] + g(rng), a[1] / a[2] + g(rng)), pb(b[0] / b[2] + g(rng), b[1] / b[2] + g(rng));
    if ((u(rng) + 1) / 2 < outliers) pb = {320 + 300 * u(rng), 240 + 200 * u(rng)};
    s.p0.push_back(pa);
    s.p1.push_back(pb);
  }
  return s;
}

TEST(Pose, EssentialRecoversPoseWithNoiseAndOutliers) {
  // Plain RANSAC (official protocol: minimal 5-point samples, no local optimisation) at
  // 0.25 px noise; MAGSAC++ (with local optimisation) at 0.5 px. 30% outliers each.
  for (auto [est, noise] : {std::pair{RobustEstimator::kRansac, 0.25}, std::pair{RobustEstimator::kMagsacPP, 0.5}}) {
    const Scene s = MakeScene(400, noise, 0.3, 7);
    RelativePoseOptions o;
    o.estimator = est;
    o.pixel_threshold = 1.0;
    const RelativePoseResult r = EstimateRelativePose(s.p0, s.p1, s.K0, s.K1, o);
    ASSERT_TRUE(r.success);
    const PoseError e = ComputePoseError(s.R, s.t, r.R, r.t);
    EXPECT_LT(e.rotation_deg, 0.5) << int(est);
    EXPECT_LT(e.translation_deg, 0.5) << int(est);
    EXPECT_GT(r.num_inliers, 150) << int(est);
  }
  // Too few matches: a failure, not a crash.
  const Scene s = MakeScene(4, 0, 0, 1);
  EXPECT_FALSE(EstimateRelativePose(s.p0, s.p1, s.K0, s.K1).success);
  EXPECT_THROW(EstimateRelativePose(s.p0, {}, s.K0, s.K1), std::invalid_argument);
}

TEST(Pose, RelativePoseComposition) {
  cv::Matx33d R0, R1, R;
  cv::Rodrigues(cv::Vec3d(0.1, 0.2, 0.3), R0);
  cv::Rodrigues(cv::Vec3d(-0.2, 0.1, 0.05), R1);
  const cv::Vec3d t0(1, 2, 3), t1(-1, 0, 2), X(0.3, -0.4, 5);
  cv::Vec3d t;
  RelativePose(R0, t0, R1, t1, &R, &t);
  const cv::Vec3d x0 = R0 * X + t0, x1 = R1 * X + t1;
  EXPECT_LT(cv::norm(R * x0 + t - x1), 1e-12);
}

TEST(Pose, HomographyEstimateAndCornerError) {
  const cv::Matx33d H(1.1, 0.05, 10, -0.03, 0.95, 5, 1e-4, -2e-4, 1);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(0, 500);
  std::vector<cv::Point2d> a, b;
  for (int i = 0; i < 200; ++i) {
    a.emplace_back(u(rng), u(rng));
    b.push_back(ApplyHomography(H, a.back()));
  }
  for (int i = 0; i < 50; ++i) b[i] = {u(rng), u(rng)};  // outliers
  const HomographyResult r = EstimateHomography(a, b);
  ASSERT_TRUE(r.success);
  EXPECT_LT(HomographyCornerError(r.H, H, 500, 500), 1e-3);
  EXPECT_GE(r.num_inliers, 150);
  EXPECT_NEAR(HomographyCornerError(cv::Matx33d::eye(), cv::Matx33d(1, 0, 3, 0, 1, 4, 0, 0, 1), 10, 10), 5.0, 1e-12);
}

TEST(Pose, FundamentalSeparatesInliersFromOutliers) {
  const Scene s = MakeScene(400, 0.25, 0.3, 11);
  // The true F = K1^-T [t]x R K0^-1: every noise-free correspondence satisfies it.
  const cv::Matx33d tx(0, -s.t[2], s.t[1], s.t[2], 0, -s.t[0], -s.t[1], s.t[0], 0);
  const cv::Matx33d F_true = s.K1.inv().t() * tx * s.R * s.K0.inv();
  auto line_dist = [](const cv::Matx33d& F, const cv::Point2d& a, const cv::Point2d& b) {
    const cv::Vec3d l = F * cv::Vec3d(a.x, a.y, 1);
    return std::abs(l.dot(cv::Vec3d(b.x, b.y, 1))) / std::hypot(l[0], l[1]);
  };
  const FundamentalResult r = EstimateFundamental(s.p0, s.p1);
  ASSERT_TRUE(r.success);
  int true_inliers = 0, false_inliers = 0;
  for (size_t i = 0; i < s.p0.size(); ++i) {
    true_inliers += line_dist(F_true, s.p0[i], s.p1[i]) < 1.0;
    // Plain RANSAC keeps its best minimal-sample model (no refinement), so some true
    // inliers fall just outside its 1 px band, but no gross outlier comes in.
    if (r.inliers[i]) {
      false_inliers += line_dist(F_true, s.p0[i], s.p1[i]) > 3.0;
      EXPECT_LT(line_dist(r.F, s.p0[i], s.p1[i]), 1.0 + 1e-3);  // OpenCV works in float32
    }
  }
  EXPECT_GT(true_inliers, 250);
  EXPECT_GE(r.num_inliers, 0.8 * true_inliers);
  EXPECT_LE(r.num_inliers, true_inliers + 12);  // a few outliers fall near an epipolar line by chance
  EXPECT_LE(false_inliers, 3);
  // Fewer than 15 matches (where OpenCV would switch to LMedS without a threshold): a
  // failure; mismatched inputs and bad options: errors.
  const Scene few = MakeScene(14, 0, 0, 2);
  EXPECT_FALSE(EstimateFundamental(few.p0, few.p1).success);
  const Scene enough = MakeScene(15, 0, 0, 2);
  EXPECT_TRUE(EstimateFundamental(enough.p0, enough.p1).success);
  EXPECT_THROW(EstimateFundamental(s.p0, few.p1), std::invalid_argument);
  FundamentalOptions bad;
  bad.pixel_threshold = 0;
  EXPECT_THROW(EstimateFundamental(s.p0, s.p1, bad), std::invalid_argument);
}

}  // namespace
}  // namespace dedode::geometry
