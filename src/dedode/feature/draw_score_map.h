// Detector heat maps: a dense score map (Extractor::Dense) drawn as a colour image, over
// the original photo when it is given (`dedode detect --score-map-out x.png`).
#pragma once

#include <ATen/core/Tensor.h>
#include <opencv2/core/mat.hpp>

namespace dedode::feature {

struct ScoreMapVizOptions {
  double decades = 4;    // colour range: log10 of the score from its maximum down by this many decades
  double opacity = 0.6;  // of the heat map over the photo, in (0, 1] (1 = the heat map alone)
  void Check() const;    // throws std::invalid_argument naming the bad option
};

// score_map: (H, W) float scores >= 0 (e.g. DenseFeatures::score_map). rgb: the original
// 8-bit, 16-bit or float ([0, 1]) RGB image, or empty; the map is stretched over it (pixel (i, j) of the
// map covers the photo's cells of the same relative position, as the keypoints' pixel
// convention). Returns a BGR 8-bit drawing of the photo's size (the map's without one);
// colours: OpenCV's TURBO map from the floor (dark blue) to the maximum (dark red).
cv::Mat DrawScoreMap(const at::Tensor& score_map, const cv::Mat& rgb = cv::Mat(),
                     const ScoreMapVizOptions& options = {});

}  // namespace dedode::feature
