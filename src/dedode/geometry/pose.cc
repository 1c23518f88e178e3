#include "dedode/geometry/pose.h"

#include <opencv2/calib3d.hpp>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>
#include <string>

namespace dedode::geometry {

namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

// The rules shared by the three robust estimators' options.
void CheckRobustOptions(const char* name, double pixel_threshold, double confidence, int max_iterations) {
  if (!(pixel_threshold > 0) || !std::isfinite(pixel_threshold))
    throw std::invalid_argument(std::string(name) + ": pixel_threshold must be a positive number, got " +
                                std::to_string(pixel_threshold));
  if (!(confidence > 0 && confidence < 1))
    throw std::invalid_argument(std::string(name) + ": confidence must be in (0, 1), got " +
                                std::to_string(confidence));
  if (max_iterations < 1)
    throw std::invalid_argument(std::string(name) + ": max_iterations must be >= 1, got " +
                                std::to_string(max_iterations));
}

int Method(RobustEstimator e) { return e == RobustEstimator::kRansac ? cv::RANSAC : cv::USAC_MAGSAC; }

// OpenCV's 8-bit inlier mask (one entry per match) as 0/1 flags in *inliers (already
// sized); returns the number of inliers.
int ReadInlierMask(const cv::Mat& mask, std::vector<uint8_t>* inliers) {
  int n = 0;
  for (size_t i = 0; i < inliers->size(); ++i) n += ((*inliers)[i] = mask.at<uint8_t>(int(i)) ? 1 : 0);
  return n;
}

void CheckMatches(const std::vector<cv::Point2d>& a, const std::vector<cv::Point2d>& b, const char* where) {
  if (a.size() != b.size())
    throw std::invalid_argument(std::string(where) + ": " + std::to_string(a.size()) + " points in image 0 but " +
                                std::to_string(b.size()) + " in image 1");
  for (size_t i = 0; i < a.size(); ++i)
    if (!std::isfinite(a[i].x) || !std::isfinite(a[i].y) || !std::isfinite(b[i].x) || !std::isfinite(b[i].y))
      throw std::invalid_argument(std::string(where) + ": non-finite coordinate in match " + std::to_string(i));
}

// (K[:2,:2])^-1 (p - c): the official normalisation.
std::vector<cv::Point2d> Normalise(const std::vector<cv::Point2d>& p, const cv::Matx33d& K) {
  const cv::Matx22d A(K(0, 0), K(0, 1), K(1, 0), K(1, 1));
  const cv::Matx22d Ai = A.inv();
  std::vector<cv::Point2d> out(p.size());
  for (size_t i = 0; i < p.size(); ++i) {
    const cv::Vec2d v = Ai * cv::Vec2d(p[i].x - K(0, 2), p[i].y - K(1, 2));
    out[i] = {v[0], v[1]};
  }
  return out;
}

double MeanAbs2x2(const cv::Matx33d& K) {
  return (std::abs(K(0, 0)) + std::abs(K(0, 1)) + std::abs(K(1, 0)) + std::abs(K(1, 1))) / 4.0;
}

}  // namespace

void RelativePoseOptions::Check() const {
  CheckRobustOptions("RelativePoseOptions", pixel_threshold, confidence, max_iterations);
}
void HomographyOptions::Check() const {
  CheckRobustOptions("HomographyOptions", pixel_threshold, confidence, max_iterations);
}
void FundamentalOptions::Check() const {
  CheckRobustOptions("FundamentalOptions", pixel_threshold, confidence, max_iterations);
}

RelativePoseResult EstimateRelativePose(const std::vector<cv::Point2d>& pts0, const std::vector<cv::Point2d>& pts1,
                                        const cv::Matx33d& K0, const cv::Matx33d& K1, const RelativePoseOptions& o) {
  o.Check();
  CheckMatches(pts0, pts1, "EstimateRelativePose");
  if (!(o.pixel_threshold > 0) || !(o.confidence > 0 && o.confidence < 1))
    throw std::invalid_argument("EstimateRelativePose: threshold must be > 0 and confidence in (0, 1)");
  RelativePoseResult r;
  r.inliers.assign(pts0.size(), 0);
  if (pts0.size() < 5) return r;
  const std::vector<cv::Point2d> n0 = Normalise(pts0, K0), n1 = Normalise(pts1, K1);
  const double thr = o.pixel_threshold / (MeanAbs2x2(K0) + MeanAbs2x2(K1));
  cv::Mat mask;
  cv::Mat E;
  try {
    E = cv::findEssentialMat(n0, n1, cv::Mat::eye(3, 3, CV_64F), Method(o.estimator), o.confidence, thr,
                             o.estimator == RobustEstimator::kRansac ? 1000 : o.max_iterations, mask);
  } catch (const cv::Exception&) {
    return r;
  }
  if (E.empty() || E.rows % 3 != 0) return r;
  int best = 0;
  for (int k = 0; k < E.rows / 3; ++k) {
    cv::Mat R, t;
    cv::Mat m = mask.clone();
    const int n = cv::recoverPose(E.rowRange(3 * k, 3 * k + 3), n0, n1, cv::Mat::eye(3, 3, CV_64F), R, t, 1e9, m);
    if (n > best) {
      best = n;
      r.success = true;
      r.R = cv::Matx33d(R);
      r.t = cv::Vec3d(t);
      r.num_inliers = n;
      // The inlier mask reported is RANSAC's (findEssentialMat), for every candidate.
      ReadInlierMask(mask, &r.inliers);
    }
  }
  return r;
}

PoseError ComputePoseError(const cv::Matx33d& R_gt, const cv::Vec3d& t_gt, const cv::Matx33d& R, const cv::Vec3d& t) {
  PoseError e;
  const double n = cv::norm(t) * cv::norm(t_gt);
  double et = n > 0 ? std::acos(std::clamp(t.dot(t_gt) / n, -1.0, 1.0)) * kRadToDeg : 90.0;
  e.translation_deg = std::min(et, 180.0 - et);
  const cv::Matx33d D = R.t() * R_gt;
  const double c = std::clamp((cv::trace(D) - 1) / 2, -1.0, 1.0);
  e.rotation_deg = std::abs(std::acos(c)) * kRadToDeg;
  return e;
}

std::vector<double> PoseAuc(const std::vector<double>& errors_in, const std::vector<double>& thresholds) {
  for (const double t : thresholds)
    if (!(t > 0) || !std::isfinite(t))
      throw std::invalid_argument("PoseAuc: thresholds must be positive finite numbers, got " + std::to_string(t));
  for (const double err : errors_in)  // inf (a failed estimate) sorts last; NaN has no place in the order
    if (std::isnan(err)) throw std::invalid_argument("PoseAuc: an error is NaN");
  std::vector<double> errors = errors_in;
  std::stable_sort(errors.begin(), errors.end());
  const size_t n = errors.size();
  std::vector<double> e(n + 1, 0.0), rec(n + 1, 0.0);
  for (size_t i = 0; i < n; ++i) {
    e[i + 1] = errors[i];
    rec[i + 1] = double(i + 1) / double(n);
  }
  std::vector<double> aucs;
  for (double t : thresholds) {
    // np.searchsorted(errors, t) (left): first index with e[idx] >= t.
    const size_t last = size_t(std::lower_bound(e.begin(), e.end(), t) - e.begin());
    // r = recall[:last] + [recall[last-1]], x = errors[:last] + [t]
    std::vector<double> r(rec.begin(), rec.begin() + last), x(e.begin(), e.begin() + last);
    r.push_back(rec[last - 1]);
    x.push_back(t);
    double area = 0;
    for (size_t i = 1; i < x.size(); ++i) area += (x[i] - x[i - 1]) * (r[i] + r[i - 1]) / 2;
    aucs.push_back(area / t);
  }
  return aucs;
}

void RelativePose(const cv::Matx33d& R0, const cv::Vec3d& t0, const cv::Matx33d& R1, const cv::Vec3d& t1,
                  cv::Matx33d* R, cv::Vec3d* t) {
  *R = R1 * R0.t();
  *t = t1 - (*R) * t0;
}

HomographyResult EstimateHomography(const std::vector<cv::Point2d>& pts0, const std::vector<cv::Point2d>& pts1,
                                    const HomographyOptions& o) {
  o.Check();
  CheckMatches(pts0, pts1, "EstimateHomography");
  HomographyResult r;
  r.inliers.assign(pts0.size(), 0);
  if (pts0.size() < 4) return r;
  cv::Mat mask;
  cv::Mat H;
  try {
    H = cv::findHomography(pts0, pts1, Method(o.estimator), o.pixel_threshold, mask, o.max_iterations, o.confidence);
  } catch (const cv::Exception&) {
    return r;
  }
  if (H.empty()) return r;
  r.success = true;
  r.H = cv::Matx33d(H);
  r.num_inliers = ReadInlierMask(mask, &r.inliers);
  return r;
}

FundamentalResult EstimateFundamental(const std::vector<cv::Point2d>& pts0, const std::vector<cv::Point2d>& pts1,
                                      const FundamentalOptions& o) {
  o.Check();
  CheckMatches(pts0, pts1, "EstimateFundamental");
  if (!(o.pixel_threshold > 0) || !(o.confidence > 0 && o.confidence < 1) || o.max_iterations < 1)
    throw std::invalid_argument(
        "EstimateFundamental: need pixel_threshold > 0, confidence in (0, 1), "
        "max_iterations >= 1");
  FundamentalResult r;
  r.inliers.assign(pts0.size(), 0);
  // OpenCV runs RANSAC only from 15 points on (below, LMedS without a pixel threshold).
  if (pts0.size() < 15) return r;
  cv::Mat mask;
  cv::Mat F;
  try {
    F = cv::findFundamentalMat(pts0, pts1, Method(o.estimator), o.pixel_threshold, o.confidence, o.max_iterations,
                               mask);
  } catch (const cv::Exception&) {
    return r;
  }
  if (F.rows != 3 || F.cols != 3) return r;  // 7-point fallbacks may stack several solutions
  r.success = true;
  r.F = cv::Matx33d(F);
  r.num_inliers = ReadInlierMask(mask, &r.inliers);
  return r;
}

cv::Point2d ApplyHomography(const cv::Matx33d& H, const cv::Point2d& p) {
  const cv::Vec3d q = H * cv::Vec3d(p.x, p.y, 1.0);
  return {q[0] / q[2], q[1] / q[2]};
}

double HomographyCornerError(const cv::Matx33d& H_est, const cv::Matx33d& H_gt, int w, int h) {
  const cv::Point2d corners[4] = {{0, 0}, {double(w), 0}, {0, double(h)}, {double(w), double(h)}};
  double sum = 0;
  for (const auto& c : corners) sum += cv::norm(ApplyHomography(H_est, c) - ApplyHomography(H_gt, c));
  return sum / 4;
}

}  // namespace dedode::geometry
