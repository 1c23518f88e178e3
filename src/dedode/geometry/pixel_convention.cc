#include "dedode/geometry/pixel_convention.h"

#include <ATen/ATen.h>

#include <sstream>
#include <stdexcept>
#include <string>

namespace dedode::geometry {

at::Tensor KeypointsToOpenCv(const at::Tensor& k) { return k.to(at::kFloat) - float(kOpenCvPixelOffset); }
at::Tensor KeypointsFromOpenCv(const at::Tensor& k) { return k.to(at::kFloat) + float(kOpenCvPixelOffset); }

std::vector<cv::Point2d> PointsOf(const at::Tensor& keypoints) {
  if (!keypoints.defined() || keypoints.dim() != 2 || keypoints.size(1) != 2) {
    std::ostringstream got;
    if (keypoints.defined())
      got << keypoints.sizes();
    else
      got << "none";
    throw std::invalid_argument("PointsOf: expected (N, 2) keypoints, got " + got.str());
  }
  const at::Tensor k = keypoints.to(at::kCPU, at::kDouble).contiguous();
  const double* p = k.data_ptr<double>();
  std::vector<cv::Point2d> out;
  out.reserve(size_t(k.size(0)));
  for (int64_t i = 0; i < k.size(0); ++i) out.emplace_back(p[2 * i], p[2 * i + 1]);
  return out;
}

}  // namespace dedode::geometry
