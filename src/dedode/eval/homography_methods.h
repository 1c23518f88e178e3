// The methods the homography benchmark compares, behind one interface: DeDoDe (extractor +
// dual-softmax matcher) and OpenCV SIFT with Lowe's ratio test. Points are in our pixel
// convention (first pixel centre at (0.5, 0.5)).
#pragma once

#include <opencv2/core.hpp>

#include <memory>
#include <string>
#include <vector>

#include "dedode/feature/extractor.h"
#include "dedode/feature/feature_matcher.h"
#include "dedode/feature/steered_matcher.h"

namespace dedode::eval {

// What a method returns for a pair: matched points in pixels (centre i + 0.5) and all
// detected keypoints (for repeatability).
struct MatchedPoints {
  std::vector<cv::Point2d> kpts0, kpts1;    // all detections
  std::vector<cv::Point2d> match0, match1;  // matched pairs
};

class HomographyMethod {
 public:
  virtual ~HomographyMethod() = default;
  virtual std::string name() const = 0;
  virtual MatchedPoints Match(const cv::Mat& rgb0, const cv::Mat& rgb1) = 0;
};

struct SiftOptions {
  int num_features = 8000;  // cv::SIFT nfeatures (0 = unlimited)
  double ratio = 0.8;       // Lowe's ratio test threshold
  bool mutual = true;       // also require mutual nearest neighbours
  void Check() const;       // throws std::invalid_argument naming the bad option
};
std::unique_ptr<HomographyMethod> MakeSiftMethod(const SiftOptions& options = {});
// DeDoDe detector + descriptor + a matcher (dual-softmax or LightGlue); `label` names it
// in the results.
std::unique_ptr<HomographyMethod> MakeDeDoDeMethod(std::shared_ptr<feature::Extractor> extractor,
                                                   std::shared_ptr<const feature::FeatureMatcher> matcher,
                                                   const std::string& label = "DeDoDe");

// The same with a rotation steerer (feature/steered_matcher.h) in the matching.
std::unique_ptr<HomographyMethod> MakeSteeredDeDoDeMethod(std::shared_ptr<feature::Extractor> extractor,
                                                          const feature::SteeredMatcherOptions& matcher,
                                                          const feature::Steerer& steerer, const std::string& label,
                                                          const feature::LevelSelectionOptions& levels = {});

// DeDoDe with LightGlue on pairs turned by any angle: the turn estimated with `steerer` on
// subsets (estimate's dual-softmax settings and subset size), A turned by it, then
// LightGlue (feature/steered_lightglue.h). `lightglue` must be a LightGlue matcher.
std::unique_ptr<HomographyMethod> MakeSteeredLightGlueDeDoDeMethod(
    std::shared_ptr<feature::Extractor> extractor, std::shared_ptr<const feature::FeatureMatcher> lightglue,
    const feature::SteeredMatcherOptions& estimate, const feature::Steerer& steerer, const std::string& label);

}  // namespace dedode::eval
