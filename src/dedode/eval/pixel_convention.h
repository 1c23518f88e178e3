// Our pixel convention (first pixel centre at (0.5, 0.5)) <-> OpenCV's (centre at (0, 0)),
// for the homography benchmark's methods and metrics.
#pragma once

#include <opencv2/core.hpp>

#include "dedode/geometry/pose.h"

namespace dedode::eval {

inline cv::Point2d ToCv(const cv::Point2d& p) { return {p.x - 0.5, p.y - 0.5}; }
inline cv::Point2d FromCv(const cv::Point2d& p) { return {p.x + 0.5, p.y + 0.5}; }

// Applies an OpenCV-convention homography to a point in our convention.
inline cv::Point2d WarpPoint(const cv::Matx33d& H, const cv::Point2d& p) {
  return FromCv(geometry::ApplyHomography(H, ToCv(p)));
}

}  // namespace dedode::eval
