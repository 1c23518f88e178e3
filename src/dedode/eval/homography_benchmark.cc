#include "dedode/eval/homography_benchmark.h"

#include <nlohmann/json.hpp>
#include <opencv2/flann.hpp>

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "dedode/eval/pixel_convention.h"
#include "dedode/util/interrupt.h"

namespace dedode::eval {

void HomographyBenchmarkOptions::Check() const {
  if (thresholds.empty()) throw std::invalid_argument("HomographyBenchmarkOptions: no pixel thresholds");
  for (double t : thresholds)
    if (!(t > 0)) throw std::invalid_argument("HomographyBenchmarkOptions: thresholds must be > 0 px");
  if (!(repeatability_px > 0)) throw std::invalid_argument("HomographyBenchmarkOptions: repeatability_px must be > 0");
  estimator.Check();
}
namespace {

bool Inside(const cv::Point2d& p, int w, int h) { return p.x >= 0 && p.y >= 0 && p.x < w && p.y < h; }

// Share of keypoints of A (warped into B's frame, inside B) with a keypoint of B within r.
double OneWayRepeatability(const std::vector<cv::Point2d>& a, const std::vector<cv::Point2d>& b, const cv::Matx33d& H,
                           int wb, int hb, double r) {
  if (a.empty() || b.empty()) return 0;
  cv::Mat pts(int(b.size()), 2, CV_32F);
  for (size_t i = 0; i < b.size(); ++i) {
    pts.at<float>(int(i), 0) = float(b[i].x);
    pts.at<float>(int(i), 1) = float(b[i].y);
  }
  cv::flann::Index index(pts, cv::flann::KDTreeIndexParams(1));
  int visible = 0, repeated = 0;
  for (const auto& p : a) {
    const cv::Point2d q = WarpPoint(H, p);
    if (!Inside(q, wb, hb)) continue;
    ++visible;
    std::vector<float> query{float(q.x), float(q.y)}, dist(1);
    std::vector<int> idx(1);
    index.knnSearch(query, idx, dist, 1, cv::flann::SearchParams(32));
    if (dist[0] <= r * r) ++repeated;
  }
  return visible ? double(repeated) / visible : 0;
}

}  // namespace

HomographyMethodResult RunHomographyBenchmark(const std::vector<HomographyPair>& pairs, HomographyMethod& method,
                                              const HomographyBenchmarkOptions& o) {
  o.Check();
  HomographyMethodResult r;
  r.method = method.name();
  r.mma.assign(o.thresholds.size(), 0);
  r.h_accuracy.assign(o.thresholds.size(), 0);
  if (pairs.empty()) throw std::invalid_argument("homography benchmark: no pairs");
  for (const auto& p : pairs) {
    const MatchedPoints m = method.Match(p.image0, p.image1);
    r.mean_matches += double(m.match0.size());
    r.mean_keypoints += double(m.kpts0.size() + m.kpts1.size()) / 2;
    // MMA: share of matches whose ground-truth reprojection error is below t.
    for (size_t t = 0; t < o.thresholds.size(); ++t) {
      int good = 0;
      for (size_t k = 0; k < m.match0.size(); ++k)
        good += cv::norm(WarpPoint(p.H, m.match0[k]) - m.match1[k]) <= o.thresholds[t];
      r.mma[t] += m.match0.empty() ? 0 : double(good) / double(m.match0.size());
    }
    // Homography estimation on OpenCV-convention points.
    std::vector<cv::Point2d> a, b;
    for (size_t k = 0; k < m.match0.size(); ++k) {
      a.push_back(geometry::ToOpenCv(m.match0[k]));
      b.push_back(geometry::ToOpenCv(m.match1[k]));
    }
    const geometry::HomographyResult est = geometry::EstimateHomography(a, b, o.estimator);
    const double ce = est.success ? geometry::HomographyCornerError(est.H, p.H, p.image0.cols, p.image0.rows) : 1e3;
    r.corner_errors.push_back(ce);
    r.mean_corner_error += std::min(ce, 1e3);
    for (size_t t = 0; t < o.thresholds.size(); ++t) r.h_accuracy[t] += ce <= o.thresholds[t];
    // Repeatability, symmetric.
    const double r01 = OneWayRepeatability(m.kpts0, m.kpts1, p.H, p.image1.cols, p.image1.rows, o.repeatability_px);
    const double r10 =
        OneWayRepeatability(m.kpts1, m.kpts0, p.H.inv(), p.image0.cols, p.image0.rows, o.repeatability_px);
    r.repeatability += (r01 + r10) / 2;
    if (util::StopRequested() && r.corner_errors.size() < pairs.size()) {
      r.stopped = true;
      break;
    }
  }
  const double n = double(r.corner_errors.size());
  for (auto& v : r.mma) v /= n;
  for (auto& v : r.h_accuracy) v /= n;
  r.mean_corner_error /= n;
  r.repeatability /= n;
  r.mean_matches /= n;
  r.mean_keypoints /= n;
  return r;
}

std::string FormatHomographyTable(const std::vector<HomographyMethodResult>& results,
                                  const HomographyBenchmarkOptions& o) {
  std::ostringstream s;
  s << "| method |";
  for (double t : o.thresholds) s << " MMA@" << t << "px |";
  for (double t : o.thresholds) s << " H acc@" << t << "px |";
  s << " mean corner err px | repeat.@" << o.repeatability_px << "px | matches | keypoints |\n|---|";
  for (size_t i = 0; i < 2 * o.thresholds.size() + 4; ++i) s << "---|";
  s << "\n";
  char buf[32];
  for (const auto& r : results) {
    s << "| " << r.method << " |";
    for (double v : r.mma) {
      std::snprintf(buf, sizeof buf, " %.3f |", v);
      s << buf;
    }
    for (double v : r.h_accuracy) {
      std::snprintf(buf, sizeof buf, " %.3f |", v);
      s << buf;
    }
    std::snprintf(buf, sizeof buf, " %.2f |", r.mean_corner_error);
    s << buf;
    std::snprintf(buf, sizeof buf, " %.3f |", r.repeatability);
    s << buf;
    std::snprintf(buf, sizeof buf, " %.0f | %.0f |\n", r.mean_matches, r.mean_keypoints);
    s << buf;
  }
  return s.str();
}

std::string HomographyResultsJson(const std::vector<HomographyMethodResult>& results,
                                  const HomographyBenchmarkOptions& o) {
  nlohmann::json j;
  j["thresholds_px"] = o.thresholds;
  j["repeatability_px"] = o.repeatability_px;
  for (const auto& r : results)
    j["methods"].push_back({{"method", r.method},
                            {"mma", r.mma},
                            {"h_accuracy", r.h_accuracy},
                            {"mean_corner_error_px", r.mean_corner_error},
                            {"repeatability", r.repeatability},
                            {"mean_matches", r.mean_matches},
                            {"mean_keypoints", r.mean_keypoints},
                            {"corner_errors_px", r.corner_errors}});
  return j.dump(1);
}

}  // namespace dedode::eval
