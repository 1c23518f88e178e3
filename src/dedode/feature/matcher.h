// Dual-softmax matching (official DeDoDe/matchers/dual_softmax_matcher.py and
// utils.dual_softmax_matcher): P = softmax_rows(S) * softmax_cols(S) with
// S = inv_temperature * <d_A, d_B> (optionally on L2-normalised descriptions); a pair
// (i, j) matches when P[i, j] is the maximum of its row and of its column and exceeds
// the threshold.
//
// Unlike the official code this never materialises the N x M probability matrices: it
// runs two blocked passes over row strips (first the row / column log-sum-exps, then the
// fused row / column maxima); the similarity matrix is kept between the passes only when
// it fits in half the memory budget, so memory stays bounded whatever N and M are.
#pragma once

#include <ATen/core/Tensor.h>

#include <cstdint>
#include <string>
#include <vector>

namespace dedode::feature {

struct MatcherOptions {
  bool normalize = true;            // L2-normalise descriptions first (benchmark setting)
  double inv_temperature = 20.0;    // multiplies the similarities (benchmark: 20)
  double threshold = 0.01;          // minimum P of a match, in [0, 1) (benchmark: 0.01)
  bool fused_kernels = true;        // CPU with AVX-512: single-read strip passes (false: tensor ops)
  int64_t memory_budget_mb = 1024;  // bound on the matcher's working memory: the N x M
                                    // similarities are kept if they fit in half of it,
                                    // else recomputed; strips use the other half

  void Check() const;  // throws std::invalid_argument on bad values
};

struct Matches {
  at::Tensor indices;        // (K, 2) int64: (i into A, j into B), sorted by i
  at::Tensor probabilities;  // (K,) float32: P[i, j]
};

// desc_a: (N, D), desc_b: (M, D) (a leading batch dim of 1 is accepted).
Matches DualSoftmaxMatch(const at::Tensor& desc_a, const at::Tensor& desc_b, const MatcherOptions& options = {});

// The same match on S[i, j] = max_k <a_k[i], b[j]> over versions a_k of A's descriptions
// (the steered copies of rotation_steerers' MaxSimilarityMatcher; `normalize` applies to
// each version), with the same memory bound.
Matches DualSoftmaxMatchMaxOver(const std::vector<at::Tensor>& desc_a_versions, const at::Tensor& desc_b,
                                const MatcherOptions& options = {});

// Throws std::invalid_argument naming `what` and the first bad row when the (N, D) `d`
// holds NaN or infinity: one such row would make every row's and column's softmax NaN, i.e.
// an empty match with no error.
void CheckFiniteDescriptions(const at::Tensor& d, const std::string& what);

// The rows of the (N, D) `d` scaled to unit L2 norm, a zero row left zero (as
// torch.nn.functional.normalize; the official `x / x.norm()` turns it into NaN, which
// empties the whole match); throws as CheckFiniteDescriptions.
at::Tensor NormalizedDescriptions(const at::Tensor& d, const std::string& what);

}  // namespace dedode::feature
