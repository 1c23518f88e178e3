#include "dedode/eval/homography_benchmark.h"

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <stdexcept>

#include "dedode/io/image.h"

namespace dedode::eval {
namespace {

// Our pixel convention (centre i + 0.5) <-> OpenCV's (centre i).
cv::Point2d ToCv(const cv::Point2d& p) { return {p.x - 0.5, p.y - 0.5}; }
cv::Point2d FromCv(const cv::Point2d& p) { return {p.x + 0.5, p.y + 0.5}; }

cv::Point2d Warp(const cv::Matx33d& H, const cv::Point2d& p) { return FromCv(geometry::ApplyHomography(H, ToCv(p))); }

class SiftMethod : public HomographyMethod {
 public:
  explicit SiftMethod(const SiftOptions& o) : o_(o), sift_(cv::SIFT::create(o.num_features)) {}
  std::string name() const override { return "SIFT (OpenCV) + ratio " + std::to_string(o_.ratio).substr(0, 4); }
  MatchedPoints Match(const cv::Mat& rgb0, const cv::Mat& rgb1) override {
    std::vector<cv::KeyPoint> k0, k1;
    cv::Mat d0, d1, g0, g1;
    cv::cvtColor(rgb0, g0, cv::COLOR_RGB2GRAY);
    cv::cvtColor(rgb1, g1, cv::COLOR_RGB2GRAY);
    sift_->detectAndCompute(g0, cv::noArray(), k0, d0);
    sift_->detectAndCompute(g1, cv::noArray(), k1, d1);
    MatchedPoints m;
    for (const auto& k : k0) m.kpts0.push_back(FromCv(cv::Point2d(k.pt)));
    for (const auto& k : k1) m.kpts1.push_back(FromCv(cv::Point2d(k.pt)));
    if (k0.size() < 2 || k1.size() < 2) return m;
    cv::BFMatcher bf(cv::NORM_L2);
    std::vector<std::vector<cv::DMatch>> knn01, knn10;
    bf.knnMatch(d0, d1, knn01, 2);
    std::vector<int> back(k1.size(), -1);
    if (o_.mutual) {
      std::vector<std::vector<cv::DMatch>> nn10;
      bf.knnMatch(d1, d0, nn10, 1);
      for (const auto& v : nn10)
        if (!v.empty()) back[v[0].queryIdx] = v[0].trainIdx;
    }
    for (const auto& v : knn01) {
      if (v.size() < 2 || v[0].distance >= o_.ratio * v[1].distance) continue;
      if (o_.mutual && back[v[0].trainIdx] != v[0].queryIdx) continue;
      m.match0.push_back(m.kpts0[v[0].queryIdx]);
      m.match1.push_back(m.kpts1[v[0].trainIdx]);
    }
    return m;
  }

 private:
  SiftOptions o_;
  cv::Ptr<cv::SIFT> sift_;
};

class DeDoDeMethod : public HomographyMethod {
 public:
  DeDoDeMethod(std::shared_ptr<feature::Extractor> ex, const feature::MatcherOptions& m, std::string label)
      : ex_(std::move(ex)), m_(m), label_(std::move(label)) {}
  std::string name() const override { return label_; }
  MatchedPoints Match(const cv::Mat& rgb0, const cv::Mat& rgb1) override {
    const auto& size = ex_->options().size;
    const feature::ImageFeatures f0 = ex_->Extract(io::PrepareImage(rgb0, size));
    const feature::ImageFeatures f1 = ex_->Extract(io::PrepareImage(rgb1, size));
    const feature::Matches mt = feature::DualSoftmaxMatch(f0.descriptions, f1.descriptions, m_);
    MatchedPoints m;
    auto a = f0.keypoints.accessor<float, 2>(), b = f1.keypoints.accessor<float, 2>();
    for (int64_t i = 0; i < a.size(0); ++i) m.kpts0.emplace_back(a[i][0], a[i][1]);
    for (int64_t i = 0; i < b.size(0); ++i) m.kpts1.emplace_back(b[i][0], b[i][1]);
    const at::Tensor idx = mt.indices.to(at::kCPU);
    auto ii = idx.accessor<int64_t, 2>();
    for (int64_t k = 0; k < idx.size(0); ++k) {
      m.match0.push_back(m.kpts0[ii[k][0]]);
      m.match1.push_back(m.kpts1[ii[k][1]]);
    }
    return m;
  }

 private:
  std::shared_ptr<feature::Extractor> ex_;
  feature::MatcherOptions m_;
  std::string label_;
};

bool Inside(const cv::Point2d& p, int w, int h) { return p.x >= 0 && p.y >= 0 && p.x < w && p.y < h; }

// Share of keypoints of A (warped into B's frame, inside B) with a keypoint of B within r.
double OneWayRepeatability(const std::vector<cv::Point2d>& a, const std::vector<cv::Point2d>& b,
                           const cv::Matx33d& H, int wb, int hb, double r) {
  if (a.empty() || b.empty()) return 0;
  cv::Mat pts(int(b.size()), 2, CV_32F);
  for (size_t i = 0; i < b.size(); ++i) {
    pts.at<float>(int(i), 0) = float(b[i].x);
    pts.at<float>(int(i), 1) = float(b[i].y);
  }
  cv::flann::Index index(pts, cv::flann::KDTreeIndexParams(1));
  int visible = 0, repeated = 0;
  for (const auto& p : a) {
    const cv::Point2d q = Warp(H, p);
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

std::unique_ptr<HomographyMethod> MakeSiftMethod(const SiftOptions& o) { return std::make_unique<SiftMethod>(o); }

std::unique_ptr<HomographyMethod> MakeDeDoDeMethod(std::shared_ptr<feature::Extractor> ex,
                                                   const feature::MatcherOptions& m, const std::string& label) {
  if (!ex) throw std::invalid_argument("MakeDeDoDeMethod: no extractor");
  return std::make_unique<DeDoDeMethod>(std::move(ex), m, label);
}

HomographyMethodResult RunHomographyBenchmark(const std::vector<HomographyPair>& pairs, HomographyMethod& method,
                                              const HomographyBenchmarkOptions& o) {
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
        good += cv::norm(Warp(p.H, m.match0[k]) - m.match1[k]) <= o.thresholds[t];
      r.mma[t] += m.match0.empty() ? 0 : double(good) / double(m.match0.size());
    }
    // Homography estimation on OpenCV-convention points.
    std::vector<cv::Point2d> a, b;
    for (size_t k = 0; k < m.match0.size(); ++k) {
      a.push_back(ToCv(m.match0[k]));
      b.push_back(ToCv(m.match1[k]));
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
  }
  const double n = double(pairs.size());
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
    j["methods"].push_back({{"method", r.method}, {"mma", r.mma}, {"h_accuracy", r.h_accuracy},
                            {"mean_corner_error_px", r.mean_corner_error}, {"repeatability", r.repeatability},
                            {"mean_matches", r.mean_matches}, {"mean_keypoints", r.mean_keypoints},
                            {"corner_errors_px", r.corner_errors}});
  return j.dump(1);
}

cv::Matx33d ReadHomography(const std::string& path) {
  const std::string ext = path.size() > 4 ? path.substr(path.find_last_of('.') + 1) : "";
  cv::Matx33d H;
  if (ext == "xml" || ext == "yml" || ext == "yaml") {
    cv::FileStorage fs;
    try {
      fs.open(path, cv::FileStorage::READ);
    } catch (const cv::Exception& e) {
      throw std::runtime_error(path + ": cannot parse OpenCV FileStorage: " + e.what());
    }
    if (!fs.isOpened()) throw std::runtime_error(path + ": cannot open homography file");
    cv::Mat m;
    for (auto it = fs.root().begin(); it != fs.root().end(); ++it) {
      if ((*it).isMap() || (*it).isSeq()) {
        (*it) >> m;
        if (!m.empty()) break;
      }
    }
    if (m.empty() || m.rows != 3 || m.cols != 3)
      throw std::runtime_error(path + ": no 3x3 matrix found in the FileStorage file");
    m.convertTo(m, CV_64F);
    H = cv::Matx33d(m);
  } else {
    std::ifstream in(path);
    if (!in) throw std::runtime_error(path + ": cannot open homography file");
    for (int k = 0; k < 9; ++k)
      if (!(in >> H.val[k])) throw std::runtime_error(path + ": expected 9 numbers (a 3x3 homography)");
  }
  for (double v : H.val)
    if (!std::isfinite(v)) throw std::runtime_error(path + ": non-finite homography entry");
  if (std::abs(cv::determinant(H)) < 1e-12) throw std::runtime_error(path + ": singular homography");
  return H;
}

std::vector<std::string> ListImages(const std::string& dir) {
  namespace fs = std::filesystem;
  if (!fs::is_directory(dir)) throw std::runtime_error(dir + ": not a directory");
  std::vector<std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (!e.is_regular_file()) continue;
    std::string ext = e.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
    if (ext == ".jpg" || ext == ".jpeg" || ext == ".png") out.push_back(e.path().string());
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<HomographyPair> SyntheticHomographyPairs(const std::vector<std::string>& photos, int num_pairs,
                                                     uint64_t seed, const SyntheticPairOptions& o) {
  if (photos.empty()) throw std::invalid_argument("SyntheticHomographyPairs: no photos");
  if (num_pairs <= 0) throw std::invalid_argument("SyntheticHomographyPairs: num_pairs must be positive");
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1), u01(0, 1);
  std::vector<HomographyPair> out;
  for (int n = 0; n < num_pairs; ++n) {
    const std::string& path = photos[size_t(n) % photos.size()];
    cv::Mat rgb = io::ReadImageRgb(path);
    if (rgb.depth() != CV_8U) rgb.convertTo(rgb, CV_8U, 1.0 / 257);
    const double s = double(o.max_side) / std::max(rgb.cols, rgb.rows);
    cv::Mat im0;
    cv::resize(rgb, im0, cv::Size(), s, s, cv::INTER_AREA);
    const double W = im0.cols, H = im0.rows;
    // Similarity about the centre, then a random perspective of the corners.
    const double angle = o.max_rotation_deg * u(rng);
    const double scale = o.min_scale + (o.max_scale - o.min_scale) * u01(rng);
    cv::Mat S = cv::getRotationMatrix2D(cv::Point2f(float(W / 2), float(H / 2)), angle, scale);
    cv::Matx33d Hs(S.at<double>(0, 0), S.at<double>(0, 1), S.at<double>(0, 2), S.at<double>(1, 0),
                   S.at<double>(1, 1), S.at<double>(1, 2), 0, 0, 1);
    std::vector<cv::Point2f> src{{0, 0}, {float(W), 0}, {float(W), float(H)}, {0, float(H)}}, dst;
    for (const auto& c : src)
      dst.emplace_back(float(c.x + o.max_corner_shift * W * u(rng)), float(c.y + o.max_corner_shift * H * u(rng)));
    const cv::Matx33d Hp(cv::getPerspectiveTransform(src, dst));
    HomographyPair p;
    p.name = std::filesystem::path(path).filename().string() + "#" + std::to_string(n);
    p.image0 = im0;
    p.H = Hp * Hs;
    cv::warpPerspective(im0, p.image1, cv::Mat(p.H), im0.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    if (o.photometric) {
      cv::Mat f;
      p.image1.convertTo(f, CV_32F, 1.0 / 255);
      const double gamma = std::exp(0.3 * u(rng)), contrast = 1 + 0.25 * u(rng), bright = 0.1 * u(rng);
      cv::pow(f, gamma, f);
      f = f * contrast + bright;
      cv::Mat noise(f.size(), f.type());
      cv::RNG cvrng(seed * 7919 + uint64_t(n));
      cvrng.fill(noise, cv::RNG::NORMAL, 0, 0.01);
      f += noise;
      f.convertTo(p.image1, CV_8U, 255);
    }
    out.push_back(std::move(p));
  }
  return out;
}

}  // namespace dedode::eval
