// Pixel conventions. dedode's pixel coordinates (feature::ImageFeatures, match outputs, the
// official to_pixel_coords, COLMAP) put pixel i over [i, i + 1), so the first pixel's
// centre is (0.5, 0.5); OpenCV and hloc put the first pixel's centre at (0, 0). Every
// conversion between the two goes through these functions.
#pragma once

#include <ATen/core/Tensor.h>
#include <opencv2/core/types.hpp>

#include <vector>

namespace dedode::geometry {

constexpr double kOpenCvPixelOffset = 0.5;  // dedode = OpenCV + 0.5

inline cv::Point2d ToOpenCv(const cv::Point2d& p) { return {p.x - kOpenCvPixelOffset, p.y - kOpenCvPixelOffset}; }
inline cv::Point2d FromOpenCv(const cv::Point2d& p) { return {p.x + kOpenCvPixelOffset, p.y + kOpenCvPixelOffset}; }
inline cv::Point2f ToOpenCv(const cv::Point2f& p) {
  return {p.x - float(kOpenCvPixelOffset), p.y - float(kOpenCvPixelOffset)};
}
inline cv::Point2f FromOpenCv(const cv::Point2f& p) {
  return {p.x + float(kOpenCvPixelOffset), p.y + float(kOpenCvPixelOffset)};
}

// (N, 2) keypoint tensors: a converted float32 copy on the same device.
at::Tensor KeypointsToOpenCv(const at::Tensor& keypoints);
at::Tensor KeypointsFromOpenCv(const at::Tensor& keypoints);

// (N, 2) keypoints (any float dtype and device) as points in the same convention, not
// shifted (e.g. for geometry::EstimateFundamental). Throws std::invalid_argument for
// another shape.
std::vector<cv::Point2d> PointsOf(const at::Tensor& keypoints);

}  // namespace dedode::geometry
