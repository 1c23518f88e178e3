#include "dedode/feature/draw_matches.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <stdexcept>

#include "dedode/util/test_util.h"

namespace dedode::feature {
namespace {

// Both images at the drawing's height side by side; a match's dot lands where its keypoint
// is, scaled (dedode's pixel convention: the centre of pixel i is i + 0.5).
TEST(DrawMatches, ScalesBothImagesToTheHeightAndDrawsAtTheKeypoints) {
  const cv::Mat a(100, 200, CV_8UC3, cv::Scalar(10, 10, 10)), b(50, 50, CV_8UC3, cv::Scalar(10, 10, 10));
  MatchVizOptions o;
  o.height = 200;
  o.opacity = 1.0;
  const cv::Mat d =
      DrawMatches(a, at::tensor({150.5f, 80.5f}).view({1, 2}), b, at::tensor({25.5f, 25.5f}).view({1, 2}), o);
  ASSERT_EQ(d.rows, 200);
  ASSERT_EQ(d.cols, 400 + 200);
  EXPECT_EQ(d.type(), CV_8UC3);
  // The dots (radius 2, a bright colour) at (301, 161) in A and (400 + 102, 102) in B.
  const auto bright = [&](int x, int y) { return d.at<cv::Vec3b>(y, x)[0] >= 64 || d.at<cv::Vec3b>(y, x)[1] >= 64; };
  EXPECT_TRUE(bright(300, 160));
  EXPECT_TRUE(bright(501, 101));
  EXPECT_FALSE(bright(100, 190));  // far from the line and the dots
}

// A 1 x 4000 strip used to ask for a 2.4-million-column canvas (~4 GB): each image is now at
// most 4 heights wide, and a 4000 x 1 strip is at least one pixel wide.
TEST(DrawMatches, ExtremeAspectRatiosStayBounded) {
  const cv::Mat wide(1, 4000, CV_8UC3, cv::Scalar(200, 0, 0)), tall(4000, 1, CV_8UC3, cv::Scalar(0, 200, 0));
  const at::Tensor k = at::tensor({0.5f, 0.5f}).view({1, 2});
  const cv::Mat d = DrawMatches(wide, k, tall, k);
  EXPECT_EQ(d.rows, 600);
  EXPECT_LE(d.cols, 4 * 600 + 1);
  EXPECT_GE(d.cols, 4 * 600);
  test::ExpectError<std::invalid_argument>([&] { DrawMatches(cv::Mat(), k, tall, k); }, {"empty image"});
  test::ExpectError<std::invalid_argument>([&] { DrawMatches(wide, k, tall, at::zeros({2, 2})); }, {"(K, 2)"});
}

}  // namespace
}  // namespace dedode::feature
