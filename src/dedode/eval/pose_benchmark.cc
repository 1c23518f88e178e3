#include "dedode/eval/pose_benchmark.h"

#include "dedode/util/interrupt.h"
#include "dedode/util/progress.h"
#include "dedode/util/process_stats.h"

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cstdio>
#include <iostream>
#include <numeric>
#include <random>
#include <cmath>
#include <sstream>

namespace dedode::eval {

void PoseBenchmarkOptions::Check() const {
  pose.Check();
  if (max_pairs < 0) throw std::invalid_argument("PoseBenchmarkOptions: max_pairs must be >= 0");
  if (thresholds.empty()) throw std::invalid_argument("PoseBenchmarkOptions: no AUC thresholds");
  for (double t : thresholds)
    if (!(t > 0) || !std::isfinite(t))
      throw std::invalid_argument("PoseBenchmarkOptions: AUC thresholds must be finite and > 0 degrees");
}
namespace {

using util::Clock;
double Seconds(Clock::time_point t0) { return util::MsSince(t0) / 1000; }

}  // namespace

PoseBenchmarkResult RunPoseBenchmark(const std::vector<PosePair>& all_pairs, feature::Extractor& extractor,
                                     const feature::FeatureMatcher& matcher, const FeatureCache& cache,
                                     const PoseBenchmarkOptions& o) {
  o.Check();
  std::vector<PosePair> pairs = all_pairs;
  if (o.max_pairs > 0 && int64_t(pairs.size()) > o.max_pairs) pairs.resize(size_t(o.max_pairs));
  PoseBenchmarkResult r;
  r.thresholds = o.thresholds;
  std::mt19937_64 rng(o.seed);
  double extract_ms = 0, match_ms = 0, pose_ms = 0;
  std::vector<double> errors;
  const auto t_start = Clock::now();
  auto features = [&](const std::string& rel) {
    const std::string path = o.data_root.empty() ? rel : o.data_root + "/" + rel;
    if (auto f = cache.Load(path)) {
      ++r.images_cached;
      return *f;
    }
    const auto t0 = Clock::now();
    feature::ImageFeatures f = extractor.ExtractFromPath(path);
    extract_ms += Seconds(t0) * 1000;
    ++r.images_computed;
    cache.Store(path, f);
    return f;
  };
  for (size_t p = 0; p < pairs.size(); ++p) {
    const PosePair& pp = pairs[p];
    const feature::ImageFeatures fa = features(pp.image0), fb = features(pp.image1);
    auto t0 = Clock::now();
    const feature::Matches m = matcher.Match(fa, fb).matches;
    match_ms += Seconds(t0) * 1000;
    const at::Tensor idx = m.indices.to(at::kCPU);
    std::vector<int64_t> order(size_t(idx.size(0)));
    std::iota(order.begin(), order.end(), 0);
    std::shuffle(order.begin(), order.end(), rng);
    std::vector<cv::Point2d> p0, p1;
    auto ka = fa.keypoints.accessor<float, 2>(), kb = fb.keypoints.accessor<float, 2>();
    auto ii = idx.accessor<int64_t, 2>();
    for (int64_t k : order) {
      p0.emplace_back(ka[ii[k][0]][0], ka[ii[k][0]][1]);
      p1.emplace_back(kb[ii[k][1]][0], kb[ii[k][1]][1]);
    }
    t0 = Clock::now();
    const geometry::RelativePoseResult est = geometry::EstimateRelativePose(p0, p1, pp.K0, pp.K1, o.pose);
    pose_ms += Seconds(t0) * 1000;
    PairResult pr;
    pr.image0 = pp.image0;
    pr.image1 = pp.image1;
    pr.num_matches = idx.size(0);
    pr.success = est.success;
    if (est.success) {
      const geometry::PoseError e = geometry::ComputePoseError(pp.R, pp.t, est.R, est.t);
      pr.rotation_deg = e.rotation_deg;
      pr.translation_deg = e.translation_deg;
      pr.error_deg = e.max_deg();
    } else {
      ++r.num_failed;
    }
    errors.push_back(pr.error_deg);
    r.mean_matches += double(pr.num_matches);
    r.pairs.push_back(pr);
    if (o.progress) {
      const auto auc = geometry::PoseAuc(errors, o.thresholds);
      char extra[96];
      std::snprintf(extra, sizeof extra, "AUC@%g %.1f  matches %lld", o.thresholds[0], 100 * auc[0],
                    static_cast<long long>(pr.num_matches));
      std::cerr << "\r" << util::ProgressLine(int64_t(p + 1), int64_t(pairs.size()), Seconds(t_start), extra)
                << std::flush;
    }
    if (util::StopRequested() && p + 1 < pairs.size()) {
      r.stopped = true;
      break;
    }
  }
  if (o.progress && !pairs.empty()) std::cerr << "\n";
  r.num_listed = int64_t(pairs.size());
  r.num_pairs = int64_t(r.pairs.size());
  if (r.num_pairs) {
    r.mean_matches /= double(r.num_pairs);
    r.mean_match_ms = match_ms / double(r.num_pairs);
    r.mean_pose_ms = pose_ms / double(r.num_pairs);
  }
  if (r.images_computed) r.mean_extract_ms = extract_ms / double(r.images_computed);
  r.auc = errors.empty() ? std::vector<double>(o.thresholds.size(), 0.0) : geometry::PoseAuc(errors, o.thresholds);
  return r;
}

std::string FormatPoseTable(const PoseBenchmarkResult& r, const std::string& method) {
  auto num = [](const char* fmt, double v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, fmt, v);
    return std::string(buf);
  };
  std::vector<std::string> head{"method"}, row{method};
  for (size_t i = 0; i < r.thresholds.size(); ++i) {
    head.push_back("AUC@" + num("%g", r.thresholds[i]));
    row.push_back(num("%.1f", 100 * r.auc[i]));
  }
  head.insert(head.end(), {"pairs", "failed", "mean matches", "extract ms/img", "match ms/pair", "pose ms/pair"});
  const std::string pairs_done =
      r.stopped ? std::to_string(r.num_pairs) + " of " + std::to_string(r.num_listed) + " (stopped)"
                : std::to_string(r.num_pairs);
  row.insert(row.end(), {pairs_done, std::to_string(r.num_failed), num("%.0f", r.mean_matches),
                         num("%.0f", r.mean_extract_ms), num("%.1f", r.mean_match_ms), num("%.1f", r.mean_pose_ms)});
  std::string out = "|", sep = "|", body = "|";
  for (size_t i = 0; i < head.size(); ++i) {
    out += " " + head[i] + " |";
    sep += "---|";
    body += " " + row[i] + " |";
  }
  return out + "\n" + sep + "\n" + body + "\n";
}

std::string PoseResultJson(const PoseBenchmarkResult& r, const std::string& method) {
  nlohmann::json j;
  j["method"] = method;
  j["stopped"] = r.stopped;
  j["num_listed"] = r.num_listed;
  j["thresholds_deg"] = r.thresholds;
  j["auc"] = r.auc;
  j["num_pairs"] = r.num_pairs;
  j["num_failed"] = r.num_failed;
  j["mean_matches"] = r.mean_matches;
  j["mean_extract_ms"] = r.mean_extract_ms;
  j["mean_match_ms"] = r.mean_match_ms;
  j["mean_pose_ms"] = r.mean_pose_ms;
  j["images_computed"] = r.images_computed;
  j["images_cached"] = r.images_cached;
  nlohmann::json rows = nlohmann::json::array();
  for (const auto& p : r.pairs)
    rows.push_back({{"image0", p.image0},
                    {"image1", p.image1},
                    {"matches", p.num_matches},
                    {"success", p.success},
                    {"rotation_deg", p.rotation_deg},
                    {"translation_deg", p.translation_deg},
                    {"error_deg", p.error_deg}});
  j["pairs"] = std::move(rows);
  return j.dump(1);
}

}  // namespace dedode::eval
