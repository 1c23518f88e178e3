#include "dedode/synth/scene_generator.h"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include <filesystem>
#include <random>

#include "dedode/eval/pose_pairs.h"
#include "dedode/geometry/pose.h"
#include "dedode/io/depth_h5.h"
#include "dedode/io/numpy_pickle.h"
#include "dedode/synth/test_small_scene.h"
#include "dedode/util/test_util.h"

namespace dedode::synth {
namespace {

SceneGeneratorOptions Small() { return test::SmallSceneOptions(); }

TEST(SceneGeneratorShared, DeterministicAndDepthConsistent) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train");
  const SceneGeneratorOptions o = Small();
  const Scene a = MakeScene(o), b = MakeScene(o);
  ASSERT_EQ(a.views.size(), 4u);
  EXPECT_EQ(a.views[2].R, b.views[2].R);
  cv::Mat rgb0, d0, rgb1, d1, rgb0b, d0b;
  RenderView(a, a.views[0], o.width, o.height, 1, &rgb0, &d0);
  RenderView(b, b.views[0], o.width, o.height, 1, &rgb0b, &d0b);
  EXPECT_EQ(cv::norm(rgb0, rgb0b, cv::NORM_INF), 0.0);
  RenderView(a, a.views[1], o.width, o.height, 1, &rgb1, &d1);
  // Most pixels have depth; projecting them into view 1 lands on the same colour.
  EXPECT_GT(cv::countNonZero(d0 > 0), o.width * o.height / 2);
  cv::Matx33d R;
  cv::Vec3d t;
  geometry::RelativePose(a.views[0].R, a.views[0].t, a.views[1].R, a.views[1].t, &R, &t);
  const cv::Matx33d Ki = a.views[0].K.inv();
  double diff = 0;
  int n = 0;
  for (int y = 2; y < o.height; y += 5)
    for (int x = 2; x < o.width; x += 5) {
      const float z = d0.at<float>(y, x);
      if (z <= 0) continue;
      const cv::Vec3d X = R * (Ki * cv::Vec3d(x + 0.5, y + 0.5, 1) * z) + t;
      const cv::Vec3d p = a.views[1].K * X;
      const int u = int(p[0] / p[2]), v = int(p[1] / p[2]);
      if (u < 0 || v < 0 || u >= o.width || v >= o.height) continue;
      const float z1 = d1.at<float>(v, u);
      if (z1 <= 0 || std::abs(z1 - X[2]) / z1 > 0.02) continue;  // occluded
      diff += cv::norm(cv::Vec3d(rgb0.at<cv::Vec3b>(y, x)) - cv::Vec3d(rgb1.at<cv::Vec3b>(v, u)));
      ++n;
    }
  ASSERT_GT(n, 200);
  EXPECT_LT(diff / n, 40.0) << "mean colour difference of corresponding pixels";
  EXPECT_GT(Covisibility(a.views[0], d0, a.views[1], d1), 0.05);
}

TEST(SceneGeneratorShared, WritesMegaDepthLayoutAndGroundTruthPoseIsRecovered) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train");
  const std::string root = test::TempDir();
  SceneGeneratorOptions o = Small();
  o.width = 480;  // f ~ 480 px: 0.5 px noise is ~0.06 degrees per point
  o.height = 360;
  const GeneratedScene g = GenerateScene(root, o);
  ASSERT_FALSE(g.pairs.empty());
  for (const auto& p : g.image_paths) EXPECT_TRUE(std::filesystem::exists(root + "/" + p)) << p;
  const cv::Mat depth = io::ReadDepthH5(root + "/" + g.depth_paths[0]);
  EXPECT_EQ(depth.cols, 480);
  EXPECT_EQ(depth.rows, 360);
  // Scene infos parse through the readers used by training and evaluation.
  const auto loftr = eval::ReadLoftrSceneInfo(root + "/scene_info/synth0000.npz");
  ASSERT_EQ(loftr.size(), g.pairs.size());
  io::PickleValuePtr prep = io::LoadNumpyPickle(root + "/prep_scene_info/synth0000.npy");
  EXPECT_EQ(io::ToDoubles(*prep->Get("pairs"), "pairs").size(), 2 * g.pairs.size());
  // Ground-truth correspondences from depth, with 0.5 px noise and 20% outliers: the
  // essential matrix recovers the stored relative pose within 0.5 degrees.
  // The pair with the widest baseline (translation direction well conditioned).
  size_t best = 0;
  for (size_t k = 1; k < loftr.size(); ++k)
    if (cv::norm(loftr[k].t) > cv::norm(loftr[best].t)) best = k;
  const eval::PosePair& pp = loftr[best];
  const int i = g.pairs[best].i;
  cv::Mat d = io::ReadDepthH5(root + "/" + g.depth_paths[size_t(i)]);
  std::mt19937_64 rng(1);
  std::normal_distribution<double> noise(0, 0.5);
  std::uniform_real_distribution<double> u01(0, 1);
  std::vector<cv::Point2d> p0, p1;
  const cv::Matx33d Ki = pp.K0.inv();
  for (int y = 3; y < d.rows; y += 12)
    for (int x = 3; x < d.cols; x += 12) {
      const float z = d.at<float>(y, x);
      if (z <= 0) continue;
      const cv::Vec3d X = pp.R * (Ki * cv::Vec3d(x + 0.5, y + 0.5, 1) * z) + pp.t;
      const cv::Vec3d q = pp.K1 * X;
      cv::Point2d b(q[0] / q[2] + noise(rng), q[1] / q[2] + noise(rng));
      if (u01(rng) < 0.2) b = {480 * u01(rng), 360 * u01(rng)};
      p0.emplace_back(x + 0.5 + noise(rng), y + 0.5 + noise(rng));
      p1.push_back(b);
    }
  ASSERT_GT(p0.size(), 100u);
  geometry::RelativePoseOptions po;
  po.estimator = geometry::RobustEstimator::kMagsacPP;
  po.pixel_threshold = 1.0;
  const geometry::RelativePoseResult r = geometry::EstimateRelativePose(p0, p1, pp.K0, pp.K1, po);
  ASSERT_TRUE(r.success);
  const geometry::PoseError e = geometry::ComputePoseError(pp.R, pp.t, r.R, r.t);
  EXPECT_LT(e.max_deg(), 0.5) << "R " << e.rotation_deg << " t " << e.translation_deg;
}

}  // namespace
}  // namespace dedode::synth
