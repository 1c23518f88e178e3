// Matching multi-scale features (ExtractorOptions::scales): pick one pyramid level of each
// image, then match those two levels as single-scale features.
//
// The pair of levels is estimated as the steerers' turn is (feature/steered_matcher.h,
// EstimateSteerPower), with a geometric check added: the top `subset_size` rows of each
// level are matched, and the candidate pair whose matches one fundamental matrix explains
// best (RANSAC inliers at verify_px; or simply the most mutual matches with verify_px 0)
// wins. The candidates pair the anchor level of one image (its level nearest to scale 1)
// with every level of the other, so a scale change between the images of up to the
// pyramid's range is met by matching A at scale 1 with B at the scale that undoes it (or
// the other way round). The first candidate, both anchors, wins ties, and its result is
// exactly single-scale matching of the anchors.
//
// Not in the official DeDoDe, which is single-scale. Matching all levels against all at
// once (one dual-softmax over every row) was measured first and loses: a point found at two
// scales splits the softmax (docs/MODEL.md, *Scale changes*).
#pragma once

#include <ATen/core/Tensor.h>
#include <c10/core/Device.h>

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "dedode/feature/extractor.h"
#include "dedode/feature/matcher.h"

namespace dedode::feature {

// At most this many distinct levels per image (ExtractorOptions::scales allows 8).
inline constexpr size_t kMaxPyramidLevels = 8;

// One level of a features' pyramid: its scale and its rows in the full features.
struct PyramidLevel {
  double scale = 1;
  at::Tensor rows;  // (K_l,) int64, ascending
};

// The levels of `f` in row order (ImageFeatures::keypoint_scales); one level of scale 1
// holding every row when keypoint_scales is undefined. Throws std::invalid_argument when
// keypoint_scales does not have one entry per keypoint, holds a value that is not positive
// and finite, or more than kMaxPyramidLevels distinct values.
std::vector<PyramidLevel> PyramidLevels(const ImageFeatures& f);

// The rows of `f`'s level `scale` (one of PyramidLevels(f)); throws std::invalid_argument
// when there is none.
at::Tensor LevelRows(const ImageFeatures& f, double scale);

// True when either image has more than one level.
bool IsPyramidPair(const ImageFeatures& a, const ImageFeatures& b);

// The rows `rows` of `f` (keypoints, scores, descriptions; keypoint_scales dropped).
ImageFeatures SelectRows(const ImageFeatures& f, const at::Tensor& rows);

struct LevelSelectionOptions {
  int64_t subset_size = 2000;  // top rows of each level for the estimate (all if fewer)
  double verify_px = 2.0;      // rank the level pairs by fundamental-RANSAC inliers at this many pixels of the
                               // original images; 0 = by mutual matches alone
  int verify_iterations =
      500;             // the check's RANSAC iteration cap per level pair (500 ranked the train zoom pairs as 10000 did)
  void Check() const;  // throws std::invalid_argument naming the bad option
};

struct LevelPairEstimate {
  double scale_a = 1, scale_b = 1;  // the levels
  int64_t mutual = 0;               // mutual matches of the subsets
  int64_t verified = 0;             // of which one fundamental matrix explains (= mutual when verify_px is 0)
};

// Matches two single-level features (the estimate's matcher).
using LevelMatcher = std::function<Matches(const ImageFeatures& a, const ImageFeatures& b)>;

// Every candidate pair with its counts, the chosen (most verified matches, first on ties)
// first. The subsets are each level's top rows by score (stable: equal scores keep the row
// order).
std::vector<LevelPairEstimate> EstimateLevelPair(const ImageFeatures& a, const ImageFeatures& b,
                                                 const LevelMatcher& match, const LevelSelectionOptions& options = {});

// Plain dual-softmax on `device` (the default estimate's matcher).
LevelMatcher DualSoftmaxLevelMatcher(const MatcherOptions& options, c10::Device device = c10::Device(c10::kCPU));

// `m`'s indices into the levels' rows mapped back to the full features' rows.
Matches ToFullRows(const Matches& m, const at::Tensor& rows_a, const at::Tensor& rows_b);

struct PyramidMatch {
  Matches matches;                        // indices into a's and b's full rows
  std::vector<LevelPairEstimate> levels;  // EstimateLevelPair's ranking, the matched pair first
};

// The level pair by `estimate`, then `match` on those two levels (as single-scale features).
PyramidMatch MatchPyramidLevels(const ImageFeatures& a, const ImageFeatures& b, const LevelMatcher& estimate,
                                const LevelMatcher& match, const LevelSelectionOptions& options = {});

// "A x1, B x0.71 (2000-point estimate: 120 verified of 812 mutual; next A x1, B x1: 40 of 390)".
std::string LevelPairSummary(const std::vector<LevelPairEstimate>& ranked, const LevelSelectionOptions& options);

}  // namespace dedode::feature
