// Two-view geometry as free functions on OpenCV types (PoseLib-style: const& inputs, a
// result struct out). Mirrors the official DeDoDe/utils.py: estimate_pose,
// compute_pose_error (angle_error_mat, angle_error_vec) and pose_auc.
#pragma once

#include <opencv2/core.hpp>

#include <string>
#include <vector>

namespace dedode::geometry {

enum class RobustEstimator {
  kRansac,    // cv::RANSAC, as the official benchmark
  kMagsacPP,  // cv::USAC_MAGSAC (MAGSAC++ with OpenCV's USAC framework)
};

struct RelativePoseOptions {
  double pixel_threshold = 0.5;                          // inlier threshold in pixels (official: 0.5)
  double confidence = 0.99999;                           // RANSAC confidence (official: 0.99999)
  RobustEstimator estimator = RobustEstimator::kRansac;  // robust estimator
  int max_iterations = 10000;                            // USAC iteration cap (RANSAC uses OpenCV's default)
  void Check() const;                                    // throws std::invalid_argument naming the bad option
};

struct RelativePoseResult {
  bool success = false;                // false: < 5 matches or no essential matrix found
  cv::Matx33d R = cv::Matx33d::eye();  // rotation camera 0 -> camera 1
  cv::Vec3d t;                         // unit translation direction, x1 = R x0 + t (up to scale)
  std::vector<uint8_t> inliers;        // per match (RANSAC inlier mask)
  int num_inliers = 0;                 // cheirality inliers of the chosen E (recoverPose count)
};

// Essential matrix from pixel matches with known intrinsics (official estimate_pose):
// points are normalised with K (inverse of the 2x2 block, principal point removed), the
// threshold is pixel_threshold / (mean|K0[:2,:2]| + mean|K1[:2,:2]|), and recoverPose is
// run on each candidate E, keeping the one with most inliers.
RelativePoseResult EstimateRelativePose(const std::vector<cv::Point2d>& pts0, const std::vector<cv::Point2d>& pts1,
                                        const cv::Matx33d& K0, const cv::Matx33d& K1,
                                        const RelativePoseOptions& options = {});

struct PoseError {
  double rotation_deg = 90;     // angle of R_est^T R_gt
  double translation_deg = 90;  // angle between directions, folded as min(e, 180 - e)
  double max_deg() const { return std::max(rotation_deg, translation_deg); }
};

// Official compute_pose_error for an estimate against ground truth (R_gt, t_gt).
PoseError ComputePoseError(const cv::Matx33d& R_gt, const cv::Vec3d& t_gt, const cv::Matx33d& R, const cv::Vec3d& t);

// Official pose_auc: area under the recall-vs-error curve up to each threshold (trapezoid),
// normalised by the threshold. Errors of failed estimates should be passed as 90.
std::vector<double> PoseAuc(const std::vector<double>& errors, const std::vector<double>& thresholds);

// Relative pose from two world-to-camera poses T_i = [R_i | t_i] (official
// compute_relative_pose): R = R1 R0^T, t = t1 - R t0.
void RelativePose(const cv::Matx33d& R0, const cv::Vec3d& t0, const cv::Matx33d& R1, const cv::Vec3d& t1,
                  cv::Matx33d* R, cv::Vec3d* t);

struct HomographyOptions {
  double pixel_threshold = 3.0;                          // reprojection threshold in pixels
  double confidence = 0.999;                             // RANSAC confidence
  RobustEstimator estimator = RobustEstimator::kRansac;  // robust estimator
  int max_iterations = 10000;                            // iteration cap
  void Check() const;                                    // throws std::invalid_argument naming the bad option
};

struct HomographyResult {
  bool success = false;                // false: < 4 matches or estimation failed
  cv::Matx33d H = cv::Matx33d::eye();  // maps image 0 pixels to image 1 pixels
  std::vector<uint8_t> inliers;        // per match
  int num_inliers = 0;
};

HomographyResult EstimateHomography(const std::vector<cv::Point2d>& pts0, const std::vector<cv::Point2d>& pts1,
                                    const HomographyOptions& options = {});

struct FundamentalOptions {
  double pixel_threshold = 1.0;                          // max distance of a point to its epipolar line, pixels
  double confidence = 0.999;                             // RANSAC confidence
  RobustEstimator estimator = RobustEstimator::kRansac;  // robust estimator
  int max_iterations = 10000;                            // iteration cap
  void Check() const;                                    // throws std::invalid_argument naming the bad option
};

struct FundamentalResult {
  bool success = false;                  // false: < 15 matches or estimation failed
  cv::Matx33d F = cv::Matx33d::zeros();  // x1^T F x0 = 0 for pixels x0 in image 0, x1 in image 1
  std::vector<uint8_t> inliers;          // per match: 1 = within pixel_threshold of its epipolar lines
  int num_inliers = 0;                   // count of inliers
};

// Fundamental matrix from pixel matches (OpenCV findFundamentalMat: 7-point minimal
// samples in RANSAC, or MAGSAC++): the uncalibrated two-view check of `dedode match`.
// Needs >= 15 matches (OpenCV's RANSAC minimum); fewer give success = false.
FundamentalResult EstimateFundamental(const std::vector<cv::Point2d>& pts0, const std::vector<cv::Point2d>& pts1,
                                      const FundamentalOptions& options = {});

// Mean distance of the four image corners of a width x height image mapped by H_est and
// by H_gt (the HPatches "corner error").
double HomographyCornerError(const cv::Matx33d& H_est, const cv::Matx33d& H_gt, int width, int height);

// Applies H to a pixel.
cv::Point2d ApplyHomography(const cv::Matx33d& H, const cv::Point2d& p);

}  // namespace dedode::geometry
