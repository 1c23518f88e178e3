// Match visualisation: both images side by side (scaled to a common height), a readable
// sample of the matches as thin translucent lines with their keypoints as dots, and a
// caption (e.g. how many matches and inliers there were) on a banner at the top.
#pragma once

#include <ATen/core/Tensor.h>
#include <opencv2/core/mat.hpp>

#include <string>

namespace dedode::feature {

struct MatchVizOptions {
  int height = 600;       // height of the drawing; images are scaled to it
  int max_lines = 300;    // draw at most this many matches (evenly subsampled; the caption says so)
  int thickness = 1;      // line thickness in pixels
  double opacity = 0.75;  // of the lines, in (0, 1]
  std::string caption;    // text on a banner at the top ("" = none); "drawn: k of n" is appended
  void Check() const;     // throws std::invalid_argument naming the bad option
};

// rgb_a / rgb_b: 8-bit or 16-bit RGB images; kpts: (K, 2) pixel coordinates (x, y) in the
// respective originals (pixel centres at i + 0.5). Returns a BGR 8-bit drawing.
cv::Mat DrawMatches(const cv::Mat& rgb_a, const at::Tensor& kpts_a, const cv::Mat& rgb_b, const at::Tensor& kpts_b,
                    const MatchVizOptions& options = {});

// An 8-bit BGR copy of an 8-bit, 16-bit or float ([0, 1]) RGB image (for drawings).
cv::Mat RgbToBgr8(const cv::Mat& rgb);

// Writes a drawing; throws naming the file on failure.
void WriteImage(const std::string& path, const cv::Mat& bgr);

}  // namespace dedode::feature
