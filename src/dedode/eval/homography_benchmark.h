// Homography benchmark (HPatches-style): mean matching accuracy (MMA) at 1/3/5 px,
// homography estimation accuracy (share of pairs whose mean corner error is below
// 1/3/5 px), and keypoint repeatability at 3 px. Every method (DeDoDe, OpenCV SIFT with
// Lowe's ratio test) runs through the same code path. Ground-truth homographies map
// pixel coordinates of image 0 to image 1 in OpenCV's convention (first pixel centre at
// (0, 0)); our keypoints use centres at i + 0.5, and the conversion happens here.
#pragma once

#include <opencv2/core.hpp>

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "dedode/feature/extractor.h"
#include "dedode/feature/matcher.h"
#include "dedode/geometry/pose.h"

namespace dedode::eval {

struct HomographyPair {
  std::string name;   // for reports
  cv::Mat image0, image1;  // RGB 8-bit
  cv::Matx33d H;      // image0 -> image1, OpenCV pixel convention
};

// What a method returns for a pair: matched points in pixels (centre i + 0.5) and all
// detected keypoints (for repeatability).
struct MatchedPoints {
  std::vector<cv::Point2d> kpts0, kpts1;     // all detections
  std::vector<cv::Point2d> match0, match1;   // matched pairs
};

class HomographyMethod {
 public:
  virtual ~HomographyMethod() = default;
  virtual std::string name() const = 0;
  virtual MatchedPoints Match(const cv::Mat& rgb0, const cv::Mat& rgb1) = 0;
};

struct SiftOptions {
  int num_features = 8000;   // cv::SIFT nfeatures (0 = unlimited)
  double ratio = 0.8;        // Lowe's ratio test threshold
  bool mutual = true;        // also require mutual nearest neighbours
};
std::unique_ptr<HomographyMethod> MakeSiftMethod(const SiftOptions& options = {});
// DeDoDe detector + descriptor + dual-softmax matcher; `label` names it in the results.
std::unique_ptr<HomographyMethod> MakeDeDoDeMethod(std::shared_ptr<feature::Extractor> extractor,
                                                   const feature::MatcherOptions& matcher,
                                                   const std::string& label = "DeDoDe");

struct HomographyBenchmarkOptions {
  std::vector<double> thresholds = {1, 3, 5};  // pixel thresholds for MMA and H accuracy
  double repeatability_px = 3;                  // distance for a repeated keypoint
  geometry::HomographyOptions estimator;        // robust estimator (3 px RANSAC)
};

struct HomographyMethodResult {
  std::string method;
  std::vector<double> mma;           // per threshold, mean over pairs
  std::vector<double> h_accuracy;    // per threshold, share of pairs
  double mean_corner_error = 0;      // px, failures count as 1e3
  double repeatability = 0;          // mean over pairs
  double mean_matches = 0, mean_keypoints = 0;
  std::vector<double> corner_errors; // per pair
};

HomographyMethodResult RunHomographyBenchmark(const std::vector<HomographyPair>& pairs, HomographyMethod& method,
                                              const HomographyBenchmarkOptions& options = {});

std::string FormatHomographyTable(const std::vector<HomographyMethodResult>& results,
                                  const HomographyBenchmarkOptions& options);
std::string HomographyResultsJson(const std::vector<HomographyMethodResult>& results,
                                  const HomographyBenchmarkOptions& options);

// Reads a 3x3 homography: 9 whitespace-separated numbers (HPatches H_1_x files) or an
// OpenCV FileStorage file (.xml/.yml/.yaml) whose first matrix node holds it.
cv::Matx33d ReadHomography(const std::string& path);

struct SyntheticPairOptions {
  int max_side = 640;            // image0 is resized so its longest side is this
  double max_corner_shift = 0.15;  // random perspective: corner shift, fraction of size
  double max_rotation_deg = 25;  // random in-plane rotation
  double min_scale = 0.75, max_scale = 1.3;  // random zoom
  bool photometric = true;       // brightness / contrast / gamma / noise on image1
};

// HPatches-like pairs generated from photos: image1 = warp(image0) with a random
// homography and photometric change; deterministic for a given seed.
std::vector<HomographyPair> SyntheticHomographyPairs(const std::vector<std::string>& photos, int num_pairs,
                                                     uint64_t seed, const SyntheticPairOptions& options = {});

// Photos (jpg/png) under a directory, sorted, recursively.
std::vector<std::string> ListImages(const std::string& dir);

}  // namespace dedode::eval
