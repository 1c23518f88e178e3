#include "dedode/feature/matcher.h"

#include <ATen/ATen.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "dedode/kernels/dual_softmax.h"
#include "dedode/kernels/matmul.h"
#include "dedode/models/state_dict.h"

namespace dedode::feature {

void MatcherOptions::Check() const {
  if (!(inv_temperature > 0) || !std::isfinite(inv_temperature))
    throw std::invalid_argument("inverse temperature must be a positive finite number, got " +
                                std::to_string(inv_temperature));
  if (!(threshold >= 0 && threshold < 1))
    throw std::invalid_argument("match threshold must be in [0, 1), got " + std::to_string(threshold));
  if (memory_budget_mb <= 0 || memory_budget_mb > (int64_t(1) << 30))  // (in bytes it must fit in 64 bits)
    throw std::invalid_argument("memory_budget_mb must be in [1, 2^30], got " + std::to_string(memory_budget_mb));
}

void CheckFiniteDescriptions(const at::Tensor& d, const std::string& what) {
  if (d.numel() == 0) return;
  const at::Tensor bad = at::isfinite(d).all(-1).logical_not_();
  if (!bad.any().item<bool>()) return;
  const int64_t row = bad.nonzero().flatten()[0].item<int64_t>();
  throw std::invalid_argument(what + " hold NaN or infinity (row " + std::to_string(row) + " of " +
                              std::to_string(d.size(0)) + ")");
}

at::Tensor NormalizedDescriptions(const at::Tensor& d, const std::string& what) {
  const at::Tensor norm = d.norm(2, -1, true);
  // A row with NaN / inf has a non-finite norm: the element-wise check (one more pass over
  // the descriptions) runs only then.
  if (d.numel() && !at::isfinite(norm).all().item<bool>()) {
    CheckFiniteDescriptions(d, what);
    throw std::invalid_argument(what + " hold values too large to normalise (their squares overflow float32)");
  }
  return d / norm.clamp_min(1e-12);
}

namespace {

at::Tensor Prepare(const at::Tensor& d, const char* name) {
  if (!d.defined()) throw std::invalid_argument(std::string("DualSoftmaxMatch: ") + name + " is undefined");
  at::Tensor x = d;
  if (x.dim() == 3 && x.size(0) == 1) x = x.squeeze(0);
  if (x.dim() != 2)
    throw std::invalid_argument(std::string("DualSoftmaxMatch: ") + name + " must be (N, D), got " +
                                models::ShapeString(d.sizes()));
  return x.to(at::kFloat).contiguous();
}

}  // namespace

namespace {

// The blocked matcher on S[i, j] = max over the versions a_k of <a_k[i], b[j]> (one
// version: the plain dual softmax).
Matches MatchMaxOver(const std::vector<at::Tensor>& desc_as, const at::Tensor& desc_b, const MatcherOptions& o) {
  o.Check();
  if (desc_as.empty()) throw std::invalid_argument("DualSoftmaxMatch: no descriptions for A");
  std::vector<at::Tensor> as;
  for (const at::Tensor& d : desc_as) as.push_back(Prepare(d, "descriptions A"));
  at::Tensor b = Prepare(desc_b, "descriptions B");
  for (const at::Tensor& a : as) {
    if (a.size(1) != b.size(1))
      throw std::invalid_argument("DualSoftmaxMatch: description dimensions differ: " + std::to_string(a.size(1)) +
                                  " (A) vs " + std::to_string(b.size(1)) + " (B)");
    if (a.device() != b.device()) throw std::invalid_argument("DualSoftmaxMatch: A and B on different devices");
    if (a.size(0) != as[0].size(0)) throw std::invalid_argument("DualSoftmaxMatch: versions of A differ in length");
  }
  const at::Tensor& a = as[0];
  const int64_t N = a.size(0), M = b.size(0);
  const auto lopt = a.options().dtype(at::kLong);
  Matches out;
  if (N == 0 || M == 0) {
    out.indices = at::empty({0, 2}, lopt);
    out.probabilities = at::empty({0}, a.options());
    return out;
  }
  for (size_t k = 0; k < as.size(); ++k) {
    const std::string what =
        "DualSoftmaxMatch: descriptions A" + (as.size() > 1 ? " (version " + std::to_string(k) + ")" : "");
    if (o.normalize)
      as[k] = NormalizedDescriptions(as[k], what);
    else
      CheckFiniteDescriptions(as[k], what);
    as[k] = as[k] * o.inv_temperature;
  }
  if (o.normalize)
    b = NormalizedDescriptions(b, "DualSoftmaxMatch: descriptions B");
  else
    CheckFiniteDescriptions(b, "DualSoftmaxMatch: descriptions B");
  // The similarities of a row strip: the maximum over the versions.
  const auto strip_similarities = [&](int64_t r0, int64_t n) {
    at::Tensor s = kernels::MatMulNT(as[0].narrow(0, r0, n), b);
    for (size_t k = 1; k < as.size(); ++k) at::maximum_out(s, s, kernels::MatMulNT(as[k].narrow(0, r0, n), b));
    return s;
  };
  const int64_t budget = o.memory_budget_mb * (int64_t(1) << 20);
  // ~4 strip-sized temporaries live at once; they get half the budget.
  const int64_t rows = std::clamp<int64_t>(budget / 2 / (16 * M), 1, N);
  // Keep the similarities between the passes when they fit in the other half.
  const bool keep = N * M * 4 <= budget / 2;
  std::vector<at::Tensor> kept;
  // CPU + AVX-512: fused single-read strip passes (kernels/dual_softmax.h).
  const bool fused = o.fused_kernels && a.device().is_cpu() && kernels::DualSoftmaxKernelsAvailable();

  // Pass 1: row log-sum-exps (complete per strip) and column log-sum-exps (online over
  // strips). One exp per entry: both sums share the strip's maximum as shift, which is
  // exact unless the strip spans more than ~80 nats (then rows and columns get their own
  // shifts).
  at::Tensor row_lse = at::empty({N}, a.options());
  at::Tensor col_shift = at::full({M}, -INFINITY, a.options());
  at::Tensor col_sum = at::zeros({M}, a.options());
  for (int64_t r0 = 0; r0 < N; r0 += rows) {
    const int64_t n = std::min(rows, N - r0);
    at::Tensor s = strip_similarities(r0, n);
    if (keep) kept.push_back(s);
    const auto [smin, smax] = at::aminmax(s);
    at::Tensor shift, strip_col_sum;  // this strip's column sums of exp(s - shift)
    if ((smax - smin).item<double>() < 80.0) {
      shift = smax.expand({M});
      if (fused) {
        // One read of the strip for both sums.
        const float sm = smax.item<float>();
        at::Tensor rs = at::empty({n}, a.options());
        strip_col_sum = at::zeros({M}, a.options());
        kernels::StripExpSums(s.contiguous(), sm, rs, strip_col_sum);
        row_lse.narrow(0, r0, n).copy_(rs.log_().add_(sm));
      } else {
        const at::Tensor e = (s - smax).exp_();
        row_lse.narrow(0, r0, n).copy_(e.sum(1).log_().add_(smax));
        strip_col_sum = e.sum(0);
      }
    } else {
      row_lse.narrow(0, r0, n).copy_(at::logsumexp(s, {1}));
      shift = std::get<0>(s.max(0));
      strip_col_sum = (s - shift).exp_().sum(0);
    }
    const at::Tensor nshift = at::maximum(col_shift, shift);
    col_sum = col_sum * (col_shift - nshift).exp() + strip_col_sum * (shift - nshift).exp();
    col_shift = nshift;
  }
  const at::Tensor col_lse = col_shift + col_sum.log();

  // Pass 2: P[i, j] = exp(2 S[i, j] - row_lse[i] - col_lse[j]) is monotonic in
  // S - col_lse / 2 along a row and in S - row_lse / 2 along a column, so the maxima need
  // no exp; P is evaluated only for the mutual candidates.
  const at::Tensor half_col = col_lse * 0.5, half_row = row_lse * 0.5;
  at::Tensor row_arg = at::empty({N}, lopt);
  at::Tensor col_best = at::full({M}, -INFINITY, a.options());
  at::Tensor col_arg = at::zeros({M}, lopt);
  for (int64_t r0 = 0, strip = 0; r0 < N; r0 += rows, ++strip) {
    const int64_t n = std::min(rows, N - r0);
    at::Tensor s = keep ? std::move(kept[size_t(strip)]) : strip_similarities(r0, n);
    if (fused) {
      at::Tensor ra = row_arg.narrow(0, r0, n);
      kernels::StripArgmax(s.contiguous(), half_col, half_row.narrow(0, r0, n), r0, ra, col_best, col_arg);
      continue;
    }
    row_arg.narrow(0, r0, n).copy_(std::get<1>((s - half_col.unsqueeze(0)).max(1)));
    auto [cv, ci] = s.sub_(half_row.narrow(0, r0, n).unsqueeze(1)).max(0);
    const at::Tensor better = cv > col_best;  // strict: earlier rows win ties, like argmax
    col_best = at::where(better, cv, col_best);
    col_arg = at::where(better, ci + r0, col_arg);
  }
  // Probabilities of each row's best entry, recomputed exactly from the descriptions.
  const at::Tensor b_best = b.index_select(0, row_arg);
  at::Tensor best_s = (as[0] * b_best).sum(1);
  for (size_t k = 1; k < as.size(); ++k) best_s = at::maximum(best_s, (as[k] * b_best).sum(1));
  const at::Tensor row_best = (2 * best_s - row_lse - col_lse.index_select(0, row_arg)).exp();
  at::Tensor ia = at::arange(N, lopt);
  at::Tensor mutual = (col_arg.index_select(0, row_arg) == ia).logical_and_(row_best > o.threshold);
  at::Tensor i = ia.masked_select(mutual);
  out.indices = at::stack({i, row_arg.masked_select(mutual)}, 1);
  out.probabilities = row_best.masked_select(mutual);
  return out;
}

}  // namespace

Matches DualSoftmaxMatch(const at::Tensor& desc_a, const at::Tensor& desc_b, const MatcherOptions& o) {
  return MatchMaxOver({desc_a}, desc_b, o);
}

Matches DualSoftmaxMatchMaxOver(const std::vector<at::Tensor>& desc_a_versions, const at::Tensor& desc_b,
                                const MatcherOptions& o) {
  return MatchMaxOver(desc_a_versions, desc_b, o);
}

}  // namespace dedode::feature
