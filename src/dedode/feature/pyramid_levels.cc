#include "dedode/feature/pyramid_levels.h"

#include <ATen/ATen.h>

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "dedode/geometry/pixel_convention.h"
#include "dedode/geometry/pose.h"
#include "dedode/models/state_dict.h"

namespace dedode::feature {
namespace {

void CheckScalesShape(const ImageFeatures& f, int64_t n) {
  if (f.keypoint_scales.dim() != 1 || f.keypoint_scales.size(0) != n)
    throw std::invalid_argument("keypoint_scales must be (" + std::to_string(n) + ",) like the keypoints, got " +
                                models::ShapeString(f.keypoint_scales.sizes()));
}

}  // namespace

std::vector<PyramidLevel> PyramidLevels(const ImageFeatures& f) {
  const int64_t n = f.keypoints.defined() ? f.keypoints.size(0) : 0;
  if (f.descriptions.defined() && f.descriptions.size(0) != n)
    throw std::invalid_argument("features have " + std::to_string(n) + " keypoints but " +
                                std::to_string(f.descriptions.size(0)) + " descriptions");
  if (!f.keypoint_scales.defined()) return {PyramidLevel{1.0, at::arange(n, at::kLong)}};
  CheckScalesShape(f, n);
  const at::Tensor s = f.keypoint_scales.to(at::kCPU, at::kFloat).contiguous();
  const float* p = s.data_ptr<float>();
  std::vector<PyramidLevel> levels;
  std::vector<std::vector<int64_t>> rows;
  for (int64_t i = 0; i < n; ++i) {
    size_t l = 0;
    while (l < levels.size() && float(levels[l].scale) != p[i]) ++l;
    if (l == levels.size()) {
      if (levels.size() == kMaxPyramidLevels)
        throw std::invalid_argument("keypoint_scales has more than " + std::to_string(kMaxPyramidLevels) +
                                    " distinct values; expected the pyramid levels of ExtractorOptions::scales");
      if (!(p[i] > 0) || !std::isfinite(p[i]))
        throw std::invalid_argument("keypoint_scales must be positive and finite, got " + std::to_string(p[i]) +
                                    " at row " + std::to_string(i));
      levels.push_back(PyramidLevel{double(p[i]), at::Tensor()});
      rows.emplace_back();
    }
    rows[l].push_back(i);
  }
  for (size_t l = 0; l < levels.size(); ++l) levels[l].rows = at::tensor(rows[l], at::kLong);
  if (levels.empty()) levels.push_back(PyramidLevel{1.0, at::empty({0}, at::kLong)});
  return levels;
}

at::Tensor LevelRows(const ImageFeatures& f, double scale) {
  for (const PyramidLevel& l : PyramidLevels(f))
    if (l.scale == scale) return l.rows;
  std::ostringstream msg;
  msg << "no pyramid level of scale " << scale << " in these features";
  throw std::invalid_argument(msg.str());
}

namespace {

// More than one distinct keypoint_scales value (NaN counts as distinct, so that
// PyramidLevels reports it); the shape is checked as PyramidLevels does.
bool HasSeveralLevels(const ImageFeatures& f) {
  if (!f.keypoint_scales.defined()) return false;
  const int64_t n = f.keypoints.defined() ? f.keypoints.size(0) : 0;
  CheckScalesShape(f, n);
  if (n < 2) return false;
  const at::Tensor s = f.keypoint_scales.to(at::kCPU, at::kFloat);
  const float first = s[0].item<float>();
  if (!(first > 0) || !std::isfinite(first))
    throw std::invalid_argument("keypoint_scales must be positive and finite, got " + std::to_string(first) +
                                " at row 0");
  return s.ne(first).any().item<bool>();
}

}  // namespace

bool IsPyramidPair(const ImageFeatures& a, const ImageFeatures& b) {
  return HasSeveralLevels(a) || HasSeveralLevels(b);
}

ImageFeatures SelectRows(const ImageFeatures& f, const at::Tensor& rows) {
  ImageFeatures out;
  out.width = f.width;
  out.height = f.height;
  const auto take = [&](const at::Tensor& t) {
    return t.defined() ? t.index_select(0, rows.to(t.device())) : at::Tensor();
  };
  out.keypoints = take(f.keypoints);
  out.scores = take(f.scores);
  out.descriptions = take(f.descriptions);
  return out;
}

void LevelSelectionOptions::Check() const {
  if (subset_size < 1)
    throw std::invalid_argument("--level-subset (LevelSelectionOptions::subset_size) must be >= 1, got " +
                                std::to_string(subset_size));
  if (!(verify_px >= 0) || !std::isfinite(verify_px)) {
    std::ostringstream msg;
    msg << "--level-verify-px (LevelSelectionOptions::verify_px) must be >= 0 (0 = no geometric check), got "
        << verify_px;
    throw std::invalid_argument(msg.str());
  }
  if (verify_iterations < 1)
    throw std::invalid_argument("LevelSelectionOptions::verify_iterations must be >= 1, got " +
                                std::to_string(verify_iterations));
}

namespace {

// Matches of `m` that one fundamental matrix explains (all of them when verify_px is 0).
int64_t Verified(const ImageFeatures& a, const ImageFeatures& b, const Matches& m,
                 const LevelSelectionOptions& options) {
  const int64_t n = m.indices.size(0);
  if (options.verify_px <= 0) return n;
  if (n < 15) return 0;  // too few for a fundamental matrix: no evidence for this pair
  const at::Tensor idx = m.indices.to(at::kCPU);
  const at::Tensor pa = a.keypoints.to(at::kCPU).index_select(0, idx.select(1, 0));
  const at::Tensor pb = b.keypoints.to(at::kCPU).index_select(0, idx.select(1, 1));
  geometry::FundamentalOptions o;
  o.pixel_threshold = options.verify_px;
  o.max_iterations = options.verify_iterations;
  const geometry::FundamentalResult r =
      geometry::EstimateFundamental(geometry::PointsOf(pa), geometry::PointsOf(pb), o);
  return r.success ? r.num_inliers : 0;
}

// EstimateLevelPair on levels grouped once (la = PyramidLevels(a), lb = PyramidLevels(b)).
std::vector<LevelPairEstimate> EstimateOnLevels(const ImageFeatures& a, const std::vector<PyramidLevel>& la,
                                                const ImageFeatures& b, const std::vector<PyramidLevel>& lb,
                                                const LevelMatcher& match, const LevelSelectionOptions& options) {
  options.Check();
  const auto top = [&](const ImageFeatures& f, const PyramidLevel& l) {
    // The level's best rows (Extractor::Extract already sorts each level by score; stable,
    // so equal scores keep the row order).
    at::Tensor rows = l.rows;
    if (f.scores.defined()) {
      const at::Tensor s = f.scores.to(at::kCPU, at::kFloat).index_select(0, rows);
      rows = rows.index_select(0, std::get<1>(at::sort(s, c10::optional<bool>(true), 0, /*descending=*/true)));
    }
    return SelectRows(f, rows.narrow(0, 0, std::min<int64_t>(options.subset_size, rows.size(0))));
  };
  // The anchor of each side: its level nearest to scale 1 (the first on ties).
  const auto anchor = [](const std::vector<PyramidLevel>& levels) {
    size_t best = 0;
    for (size_t k = 1; k < levels.size(); ++k)
      if (std::abs(std::log(levels[k].scale)) < std::abs(std::log(levels[best].scale))) best = k;
    return best;
  };
  const size_t a0 = anchor(la), b0 = anchor(lb);
  std::vector<std::pair<size_t, size_t>> candidates{{a0, b0}};
  for (size_t j = 0; j < lb.size(); ++j)
    if (j != b0) candidates.emplace_back(a0, j);
  for (size_t i = 0; i < la.size(); ++i)
    if (i != a0) candidates.emplace_back(i, b0);
  std::vector<LevelPairEstimate> out;
  for (const auto& [i, j] : candidates) {
    LevelPairEstimate e;
    e.scale_a = la[i].scale;
    e.scale_b = lb[j].scale;
    const ImageFeatures sa = top(a, la[i]), sb = top(b, lb[j]);
    if (sa.keypoints.size(0) > 0 && sb.keypoints.size(0) > 0) {
      const Matches m = match(sa, sb);
      e.mutual = m.indices.size(0);
      e.verified = Verified(sa, sb, m, options);
    }
    out.push_back(e);
  }
  std::stable_sort(out.begin(), out.end(),
                   [](const LevelPairEstimate& x, const LevelPairEstimate& y) { return x.verified > y.verified; });
  return out;
}

// The rows of the level `scale` of `levels`.
const at::Tensor& RowsOf(const std::vector<PyramidLevel>& levels, double scale) {
  for (const PyramidLevel& l : levels)
    if (l.scale == scale) return l.rows;
  throw std::logic_error("pyramid: the estimated level is not among the levels");
}

}  // namespace

std::vector<LevelPairEstimate> EstimateLevelPair(const ImageFeatures& a, const ImageFeatures& b,
                                                 const LevelMatcher& match, const LevelSelectionOptions& options) {
  return EstimateOnLevels(a, PyramidLevels(a), b, PyramidLevels(b), match, options);
}

LevelMatcher DualSoftmaxLevelMatcher(const MatcherOptions& options, c10::Device device) {
  return [options, device](const ImageFeatures& a, const ImageFeatures& b) {
    if (!a.descriptions.defined() || !b.descriptions.defined())
      throw std::invalid_argument("matching needs descriptions of both images");
    return DualSoftmaxMatch(a.descriptions.to(device), b.descriptions.to(device), options);
  };
}

Matches ToFullRows(const Matches& m, const at::Tensor& rows_a, const at::Tensor& rows_b) {
  Matches out;
  out.probabilities = m.probabilities;
  if (m.indices.size(0) == 0) {
    out.indices = m.indices;
    return out;
  }
  const at::Tensor idx = m.indices.to(at::kCPU);
  // Rows ascend, so matches sorted by the level's i stay sorted by the full i.
  out.indices = at::stack({rows_a.index_select(0, idx.select(1, 0)), rows_b.index_select(0, idx.select(1, 1))}, 1)
                    .to(m.indices.device());
  return out;
}

PyramidMatch MatchPyramidLevels(const ImageFeatures& a, const ImageFeatures& b, const LevelMatcher& estimate,
                                const LevelMatcher& match, const LevelSelectionOptions& options) {
  PyramidMatch out;
  const std::vector<PyramidLevel> la = PyramidLevels(a), lb = PyramidLevels(b);  // grouped once per pair
  out.levels = EstimateOnLevels(a, la, b, lb, estimate, options);
  const at::Tensor &ra = RowsOf(la, out.levels[0].scale_a), &rb = RowsOf(lb, out.levels[0].scale_b);
  out.matches = ToFullRows(match(SelectRows(a, ra), SelectRows(b, rb)), ra, rb);
  return out;
}

std::string LevelPairSummary(const std::vector<LevelPairEstimate>& ranked, const LevelSelectionOptions& options) {
  std::ostringstream s;
  if (ranked.empty()) return "no level pairs";
  s << "A x" << ranked[0].scale_a << ", B x" << ranked[0].scale_b << " (" << options.subset_size
    << "-point estimate: " << ranked[0].verified << " verified of " << ranked[0].mutual << " mutual";
  if (ranked.size() > 1)
    s << "; next A x" << ranked[1].scale_a << ", B x" << ranked[1].scale_b << ": " << ranked[1].verified << " of "
      << ranked[1].mutual;
  s << ")";
  return s.str();
}

}  // namespace dedode::feature
