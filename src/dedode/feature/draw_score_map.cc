#include "dedode/feature/draw_score_map.h"

#include <ATen/ATen.h>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <stdexcept>
#include <string>

#include "dedode/feature/draw_matches.h"

namespace dedode::feature {

void ScoreMapVizOptions::Check() const {
  if (!(decades > 0 && decades <= 38))
    throw std::invalid_argument("score map drawing: decades must be in (0, 38], got " + std::to_string(decades));
  if (!(opacity > 0 && opacity <= 1))
    throw std::invalid_argument("score map drawing: opacity must be in (0, 1], got " + std::to_string(opacity));
}

cv::Mat DrawScoreMap(const at::Tensor& score_map, const cv::Mat& rgb, const ScoreMapVizOptions& options) {
  options.Check();
  if (!score_map.defined() || score_map.dim() != 2 || score_map.size(0) < 1 || score_map.size(1) < 1)
    throw std::invalid_argument("DrawScoreMap: expected an (H, W) score map");
  if (!rgb.empty() && rgb.type() != CV_8UC3 && rgb.type() != CV_16UC3 && rgb.type() != CV_32FC3)
    throw std::invalid_argument("DrawScoreMap: the photo must be 8-bit, 16-bit or float ([0, 1]) RGB");
  const at::Tensor s = score_map.to(at::kCPU, at::kFloat).contiguous();
  if (!at::isfinite(s).all().item<bool>() || s.min().item<float>() < 0)
    throw std::invalid_argument("DrawScoreMap: the score map must be finite and >= 0");
  const double top = s.max().item<double>();
  // log10, clamped to [top - decades, top] and stretched to 0..255 (a flat map is all 0).
  const double floor_value = top * std::pow(10.0, -options.decades);
  const at::Tensor level =
      top > 0 ? ((s.clamp_min(floor_value).log10() - std::log10(floor_value)) * (255.0 / options.decades))
                    .clamp(0, 255)
                    .round()
                    .to(at::kByte)
                    .contiguous()
              : at::zeros_like(s, at::kByte);
  const cv::Mat grey(int(level.size(0)), int(level.size(1)), CV_8UC1, level.data_ptr<uint8_t>());
  cv::Mat heat;
  cv::applyColorMap(grey, heat, cv::COLORMAP_TURBO);  // BGR, owns its pixels
  if (rgb.empty()) return heat;
  const cv::Mat bgr = RgbToBgr8(rgb);
  cv::Mat stretched;
  cv::resize(heat, stretched, bgr.size(), 0, 0, cv::INTER_NEAREST_EXACT);
  cv::Mat out;
  cv::addWeighted(stretched, options.opacity, bgr, 1.0 - options.opacity, 0.0, out);
  return out;
}

}  // namespace dedode::feature
