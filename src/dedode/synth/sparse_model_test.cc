#include "dedode/synth/sparse_model.h"

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <set>

#include "dedode/io/prior_detections.h"
#include "dedode/synth/test_small_scene.h"
#include "dedode/util/test_util.h"
#include "dedode/geometry/rotation.h"

namespace dedode::synth {
namespace {

struct Rendered {
  Scene scene;
  std::vector<cv::Mat> rgbs, depths;
};

Rendered SmallScene() {
  const SceneGeneratorOptions o = test::SmallSceneOptions();
  Rendered r;
  r.scene = MakeScene(o);
  for (const View& v : r.scene.views) {
    cv::Mat rgb, depth;
    RenderView(r.scene, v, o.width, o.height, 1, &rgb, &depth);
    r.rgbs.push_back(rgb);
    r.depths.push_back(depth);
  }
  return r;
}

TEST(SparseModelShared, TracksProjectOntoTheirObservationsWithConsistentDepth) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train");
  const Rendered r = SmallScene();
  const io::ColmapModel m = MakeSparseModel(r.scene, r.rgbs, r.depths, 150, 3);
  ASSERT_EQ(m.cameras.size(), 4u);
  ASSERT_EQ(m.images.size(), 4u);
  ASSERT_GT(m.points3D.size(), 50u);
  EXPECT_LE(m.points3D.size(), 4u * 150);
  // Cameras and poses: K copied unchanged (same pixel convention), world-to-camera pose.
  for (size_t k = 0; k < 4; ++k) {
    const View& v = r.scene.views[k];
    const io::ColmapCamera& c = m.cameras.at(uint32_t(k + 1));
    EXPECT_EQ(c.model, "PINHOLE");
    EXPECT_EQ(c.width, 200);
    EXPECT_EQ(c.height, 150);
    EXPECT_EQ(c.params, (std::vector<double>{v.K(0, 0), v.K(1, 1), v.K(0, 2), v.K(1, 2)}));
    const io::ColmapImage& im = m.images.at(uint32_t(k + 1));
    EXPECT_EQ(im.camera_id, k + 1);
    EXPECT_EQ(im.name, std::to_string(k) + ".jpg");
    EXPECT_LT(cv::norm(geometry::QvecToRotation(im.qvec) - v.R, cv::NORM_INF), 1e-12);
    EXPECT_EQ(im.tvec, v.t);
  }
  // Every track: >= 2 distinct views, each observation is the projection of xyz with the
  // model's own camera and pose (1e-3 px), lands on a consistent depth, and points back.
  size_t observations = 0;
  for (const auto& [id, p] : m.points3D) {
    ASSERT_GE(p.track.size(), 2u) << "point " << id;
    std::set<uint32_t> views;
    bool seeded_at_pixel_centre = false;
    for (const io::ColmapTrackElement& e : p.track) {
      EXPECT_TRUE(views.insert(e.image_id).second) << "point " << id << " seen twice in image " << e.image_id;
      const io::ColmapImage& im = m.images.at(e.image_id);
      const io::ColmapCamera& c = m.cameras.at(im.camera_id);
      ASSERT_LT(e.point2D_idx, im.points2D.size());
      const io::ColmapPoint2D& q = im.points2D[e.point2D_idx];
      EXPECT_EQ(q.point3D_id, id);
      const cv::Vec3d xc = geometry::QvecToRotation(im.qvec) * p.xyz + im.tvec;
      ASSERT_GT(xc[2], 0);
      const double u = c.params[0] * xc[0] / xc[2] + c.params[2], v = c.params[1] * xc[1] / xc[2] + c.params[3];
      EXPECT_NEAR(u, q.x, 1e-3);
      EXPECT_NEAR(v, q.y, 1e-3);
      ASSERT_TRUE(u >= 0 && v >= 0 && u < c.width && v < c.height);
      const float d = r.depths[e.image_id - 1].at<float>(int(v), int(u));  // pixel [i, i+1)
      ASSERT_GT(d, 0);
      EXPECT_LT(std::abs(d - xc[2]) / d, 0.05) << "point " << id << " in image " << e.image_id;
      // The seeding corner is a pixel centre, (i + 0.5, j + 0.5) in COLMAP's convention.
      if (std::abs(q.x - std::floor(q.x) - 0.5) < 1e-6 && std::abs(q.y - std::floor(q.y) - 0.5) < 1e-6)
        seeded_at_pixel_centre = true;
    }
    EXPECT_TRUE(seeded_at_pixel_centre) << "point " << id;
    observations += p.track.size();
  }
  // No 2-D point without its track entry.
  size_t with_3d = 0;
  for (const auto& [id, im] : m.images)
    for (size_t i = 0; i < im.points2D.size(); ++i) {
      ASSERT_GE(im.points2D[i].point3D_id, 0);
      const auto& track = m.points3D.at(im.points2D[i].point3D_id).track;
      EXPECT_TRUE(std::any_of(track.begin(), track.end(),
                              [&](const io::ColmapTrackElement& e) { return e.image_id == id && e.point2D_idx == i; }));
      ++with_3d;
    }
  EXPECT_EQ(with_3d, observations);
  // Deterministic, and the prior detections see every observation.
  const io::ColmapModel again = MakeSparseModel(r.scene, r.rgbs, r.depths, 150, 3);
  EXPECT_EQ(again.points3D.size(), m.points3D.size());
  EXPECT_EQ(again.points3D.rbegin()->second.xyz, m.points3D.rbegin()->second.xyz);
  const io::PriorDetections det = io::ComputePriorDetections(m);
  size_t rows = 0;
  for (const auto& d : det.detections) rows += d.size();
  EXPECT_EQ(rows, observations);
}

TEST(SparseModelShared, NamesAndInputChecks) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train");
  const Rendered r = SmallScene();
  const io::ColmapModel m =
      MakeSparseModel(r.scene, r.rgbs, r.depths, 20, 1, {"s_0.jpg", "s_1.jpg", "s_2.jpg", "s_3.jpg"});
  EXPECT_EQ(m.images.at(3).name, "s_2.jpg");
  EXPECT_GT(m.points3D.size(), 0u);
  EXPECT_LE(m.points3D.size(), 4u * 20);  // at most 20 seeded per image
  EXPECT_THROW(MakeSparseModel(r.scene, r.rgbs, {}, 20, 1), std::invalid_argument);
  EXPECT_THROW(MakeSparseModel(r.scene, r.rgbs, r.depths, 0, 1), std::invalid_argument);
  EXPECT_THROW(MakeSparseModel(r.scene, r.rgbs, r.depths, 20, 1, {"a.jpg"}), std::invalid_argument);
  std::vector<cv::Mat> small = r.depths;
  cv::resize(small[1], small[1], cv::Size(100, 75));
  EXPECT_THROW(MakeSparseModel(r.scene, r.rgbs, small, 20, 1), std::invalid_argument);
}

}  // namespace
}  // namespace dedode::synth
