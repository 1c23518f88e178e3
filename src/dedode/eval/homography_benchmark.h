// Homography benchmark (HPatches-style) metrics: mean matching accuracy (MMA) at 1/3/5 px,
// homography estimation accuracy (share of pairs whose mean corner error is below
// 1/3/5 px), and keypoint repeatability at 3 px. Every method (eval/homography_methods.h)
// runs through the same code path. Ground-truth homographies map pixel coordinates of
// image 0 to image 1 in OpenCV's convention (first pixel centre at (0, 0)); methods return
// points with centres at i + 0.5, and the conversion happens here (eval/pixel_convention.h).
#pragma once

#include <string>
#include <vector>

#include "dedode/eval/homography_methods.h"
#include "dedode/eval/homography_pairs.h"
#include "dedode/geometry/pose.h"

namespace dedode::eval {

struct HomographyBenchmarkOptions {
  std::vector<double> thresholds = {1, 3, 5};  // pixel thresholds for MMA and H accuracy
  double repeatability_px = 3;                 // distance for a repeated keypoint
  geometry::HomographyOptions estimator;       // robust estimator (3 px RANSAC)
  void Check() const;                          // throws std::invalid_argument naming the bad option
};

struct HomographyMethodResult {
  std::string method;
  std::vector<double> mma;         // per threshold, mean over pairs
  std::vector<double> h_accuracy;  // per threshold, share of pairs
  double mean_corner_error = 0;    // px, failures count as 1e3
  double repeatability = 0;        // mean over pairs
  double mean_matches = 0, mean_keypoints = 0;
  std::vector<double> corner_errors;  // per pair
  bool stopped = false;  // a stop signal (util/interrupt.h) ended the run after corner_errors.size() pairs
};

// Under a util::StopSignals guard a SIGINT / SIGTERM ends the run after the pair in flight
// (the means then cover the pairs done).
HomographyMethodResult RunHomographyBenchmark(const std::vector<HomographyPair>& pairs, HomographyMethod& method,
                                              const HomographyBenchmarkOptions& options = {});

std::string FormatHomographyTable(const std::vector<HomographyMethodResult>& results,
                                  const HomographyBenchmarkOptions& options);
std::string HomographyResultsJson(const std::vector<HomographyMethodResult>& results,
                                  const HomographyBenchmarkOptions& options);

}  // namespace dedode::eval
