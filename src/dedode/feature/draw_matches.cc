#include "dedode/feature/draw_matches.h"

#include <ATen/ATen.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "dedode/geometry/pixel_convention.h"
#include "dedode/util/atomic_file.h"

namespace dedode::feature {

void MatchVizOptions::Check() const {
  if (height < 16 || height > 16384) throw std::invalid_argument("MatchVizOptions: height must be in [16, 16384]");
  if (max_lines < 0) throw std::invalid_argument("MatchVizOptions: max_lines must be >= 0");
  if (thickness < 1 || thickness > 64) throw std::invalid_argument("MatchVizOptions: thickness must be in [1, 64]");
  if (!(opacity > 0 && opacity <= 1)) throw std::invalid_argument("MatchVizOptions: opacity must be in (0, 1]");
}
cv::Mat RgbToBgr8(const cv::Mat& rgb) {
  cv::Mat x;
  if (rgb.depth() == CV_16U)
    rgb.convertTo(x, CV_8U, 1.0 / 257);
  else if (rgb.depth() == CV_32F)
    rgb.convertTo(x, CV_8U, 255.0);
  else
    x = rgb;
  cv::Mat bgr;
  cv::cvtColor(x, bgr, cv::COLOR_RGB2BGR);
  return bgr;
}

namespace {

// Scaled by `scale`, at least one pixel each way (a 1 x 4000 strip scaled to 600 rows).
cv::Mat ToBgr8(const cv::Mat& rgb, double scale) {
  cv::Mat out;
  const cv::Size size(std::max(1, int(std::lround(rgb.cols * scale))), std::max(1, int(std::lround(rgb.rows * scale))));
  cv::resize(RgbToBgr8(rgb), out, size, 0, 0, cv::INTER_AREA);
  return out;
}

// The scale that brings an image to the drawing's height, capped so that it is at most
// 4 heights wide: an extreme aspect ratio (1 x 4000) would otherwise ask for a canvas of
// millions of columns (gigabytes) instead of a picture.
double DrawScale(const cv::Mat& rgb, int height) {
  return std::min(double(height) / rgb.rows, 4.0 * height / rgb.cols);
}

}  // namespace

cv::Mat DrawMatches(const cv::Mat& rgb_a, const at::Tensor& kpts_a, const cv::Mat& rgb_b, const at::Tensor& kpts_b,
                    const MatchVizOptions& o) {
  o.Check();
  if (rgb_a.empty() || rgb_b.empty()) throw std::invalid_argument("DrawMatches: empty image");
  if (kpts_a.dim() != 2 || kpts_a.size(1) != 2 || !kpts_a.sizes().equals(kpts_b.sizes()))
    throw std::invalid_argument("DrawMatches: keypoints must be two (K, 2) tensors of equal size");
  const double sa = DrawScale(rgb_a, o.height), sb = DrawScale(rgb_b, o.height);
  cv::Mat a = ToBgr8(rgb_a, sa), b = ToBgr8(rgb_b, sb);
  cv::Mat canvas(o.height, a.cols + b.cols, CV_8UC3, cv::Scalar(0, 0, 0));
  a.copyTo(canvas(cv::Rect(0, 0, a.cols, std::min(a.rows, o.height))));
  b.copyTo(canvas(cv::Rect(a.cols, 0, b.cols, std::min(b.rows, o.height))));
  at::Tensor ka = kpts_a.to(at::kCPU, at::kFloat).contiguous();
  at::Tensor kb = kpts_b.to(at::kCPU, at::kFloat).contiguous();
  const int64_t K = ka.size(0);
  const int64_t shown = std::min<int64_t>(K, o.max_lines);  // evenly spread: index i * K / shown
  const float* pa = ka.data_ptr<float>();
  const float* pb = kb.data_ptr<float>();
  cv::RNG rng(12345);
  cv::Mat lines = canvas.clone();
  std::vector<std::pair<cv::Point2f, cv::Scalar>> dots;
  int64_t drawn = 0;
  for (int64_t i = 0; i < shown; ++i, ++drawn) {
    const int64_t k = i * K / shown;
    const cv::Scalar colour(rng.uniform(64, 256), rng.uniform(64, 256), rng.uniform(64, 256));
    // Scale in dedode's convention (pixel corners at integers), then to OpenCV's centres.
    const cv::Point2f p = geometry::ToOpenCv(cv::Point2f(pa[2 * k], pa[2 * k + 1]) * float(sa));
    const cv::Point2f q =
        geometry::ToOpenCv(cv::Point2f(pb[2 * k], pb[2 * k + 1]) * float(sb)) + cv::Point2f(float(a.cols), 0.f);
    cv::line(lines, p, q, colour, o.thickness, cv::LINE_AA);
    dots.emplace_back(p, colour);
    dots.emplace_back(q, colour);
  }
  cv::addWeighted(lines, o.opacity, canvas, 1 - o.opacity, 0, canvas);
  for (const auto& [p, colour] : dots) {
    cv::circle(canvas, p, 3, cv::Scalar(0, 0, 0), -1, cv::LINE_AA);
    cv::circle(canvas, p, 2, colour, -1, cv::LINE_AA);
  }
  const std::string text =
      o.caption + (o.caption.empty() ? "" : "; ") + "drawn: " + std::to_string(drawn) + " of " + std::to_string(K);
  const double font = std::max(0.4, o.height / 1200.0);
  int base = 0;
  const cv::Size ts = cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, font, 1, &base);
  cv::Mat banner =
      canvas(cv::Rect(0, 0, std::min(canvas.cols, ts.width + 16), std::min(canvas.rows, ts.height + base + 12)));
  banner *= 0.35;  // darken behind the text
  cv::putText(canvas, text, cv::Point(8, ts.height + 6), cv::FONT_HERSHEY_SIMPLEX, font, cv::Scalar(255, 255, 255), 1,
              cv::LINE_AA);
  return canvas;
}

void WriteImage(const std::string& path, const cv::Mat& bgr) {
  // Encoded in memory, then written atomically: a full disk gives one clear error and
  // leaves the previous file as it was (util/atomic_file.h).
  const std::string ext = std::filesystem::path(path).extension().string();
  std::vector<uchar> bytes;
  bool ok = false;
  try {
    ok = !ext.empty() && cv::imencode(ext, bgr, bytes);
  } catch (const cv::Exception& e) {
    throw std::runtime_error(path + ": cannot encode image: " + e.what());
  }
  if (!ok) throw std::runtime_error(path + ": cannot encode an image as '" + ext + "' (use .png or .jpg)");
  util::WriteFileAtomically(path, std::string(bytes.begin(), bytes.end()));
}

}  // namespace dedode::feature
