#include "dedode/feature/draw_score_map.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "dedode/util/test_util.h"

namespace dedode::feature {
namespace {

// TURBO's ends: the maximum is dark red (B < R), the floor dark blue-violet (B > R).
TEST(DrawScoreMap, PeaksAreRedAndTheFloorIsBlueOverThePhotosSize) {
  at::Tensor s = at::full({8, 10}, 1e-9f);
  s[2][7] = 1.0f;
  s[5][1] = 1e-2f;  // two decades down: the middle of a 4-decade range
  const cv::Mat heat = DrawScoreMap(s);
  ASSERT_EQ(heat.size(), cv::Size(10, 8));
  ASSERT_EQ(heat.type(), CV_8UC3);
  const cv::Vec3b peak = heat.at<cv::Vec3b>(2, 7), floor = heat.at<cv::Vec3b>(0, 0), mid = heat.at<cv::Vec3b>(5, 1);
  EXPECT_GT(peak[2], 2 * peak[0]);
  EXPECT_GT(floor[0], floor[2]);
  EXPECT_GT(mid[1], 150);  // TURBO's middle is green-yellow
  // Over a 16-bit photo of 5x its size: the photo's size, the map stretched cell by cell.
  const cv::Mat photo(40, 50, CV_16UC3, cv::Scalar(65535, 0, 0));
  ScoreMapVizOptions o;
  o.opacity = 1.0;
  const cv::Mat over = DrawScoreMap(s, photo, o);
  ASSERT_EQ(over.size(), cv::Size(50, 40));
  EXPECT_EQ(over.at<cv::Vec3b>(2 * 5 + 2, 7 * 5 + 2), peak);
  EXPECT_EQ(over.at<cv::Vec3b>(2 * 5 + 4, 7 * 5 + 4), peak);
  EXPECT_NE(over.at<cv::Vec3b>(2 * 5 - 1, 7 * 5 + 2), peak);
  o.opacity = 0.5;
  const cv::Vec3b blended = DrawScoreMap(s, photo, o).at<cv::Vec3b>(0, 0);
  EXPECT_NEAR(blended[2], (255 + floor[2]) / 2.0, 1.0);  // the photo is pure red
  // A flat zero map is all floor colour, not a division by zero.
  const cv::Mat flat = DrawScoreMap(at::zeros({3, 3}));
  EXPECT_EQ(flat.at<cv::Vec3b>(1, 1), flat.at<cv::Vec3b>(0, 0));
}

TEST(DrawScoreMap, RefusesBadInputs) {
  test::ExpectError<std::invalid_argument>([] { DrawScoreMap(at::zeros({2, 3, 4})); }, {"(H, W)"});
  test::ExpectError<std::invalid_argument>([] { DrawScoreMap(at::full({2, 2}, -1.0f)); }, {">= 0"});
  test::ExpectError<std::invalid_argument>(
      [] {
        DrawScoreMap(at::ones({2, 2}), cv::Mat(4, 4, CV_8UC1, cv::Scalar(0)));
      },
      {"RGB"});
  ScoreMapVizOptions o;
  o.opacity = 0;
  test::ExpectError<std::invalid_argument>([&] { DrawScoreMap(at::ones({2, 2}), cv::Mat(), o); }, {"opacity"});
  o = ScoreMapVizOptions();
  o.decades = -1;
  test::ExpectError<std::invalid_argument>([&] { DrawScoreMap(at::ones({2, 2}), cv::Mat(), o); }, {"decades"});
}

}  // namespace
}  // namespace dedode::feature
