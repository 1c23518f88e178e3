#include "dedode/feature/matcher.h"

#include <ATen/ATen.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "dedode/models/state_dict.h"

namespace dedode::feature {

void MatcherOptions::Check() const {
  if (!(inv_temperature > 0) || !std::isfinite(inv_temperature))
    throw std::invalid_argument("inverse temperature must be a positive finite number, got " +
                                std::to_string(inv_temperature));
  if (!(threshold >= 0 && threshold < 1))
    throw std::invalid_argument("match threshold must be in [0, 1), got " + std::to_string(threshold));
  if (memory_budget_mb <= 0) throw std::invalid_argument("memory_budget_mb must be positive");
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

Matches DualSoftmaxMatch(const at::Tensor& desc_a, const at::Tensor& desc_b, const MatcherOptions& o) {
  o.Check();
  at::Tensor a = Prepare(desc_a, "descriptions A"), b = Prepare(desc_b, "descriptions B");
  if (a.size(1) != b.size(1))
    throw std::invalid_argument("DualSoftmaxMatch: description dimensions differ: " +
                                std::to_string(a.size(1)) + " (A) vs " + std::to_string(b.size(1)) + " (B)");
  if (a.device() != b.device()) throw std::invalid_argument("DualSoftmaxMatch: A and B on different devices");
  const int64_t N = a.size(0), M = b.size(0);
  const auto lopt = a.options().dtype(at::kLong);
  Matches out;
  if (N == 0 || M == 0) {
    out.indices = at::empty({0, 2}, lopt);
    out.probabilities = at::empty({0}, a.options());
    return out;
  }
  if (o.normalize) {
    a = a / a.norm(2, -1, true);
    b = b / b.norm(2, -1, true);
  }
  a = a * o.inv_temperature;
  at::Tensor bt = b.t();
  // ~4 strip-sized temporaries live at once.
  const int64_t rows = std::clamp<int64_t>(o.memory_budget_mb * (1 << 20) / (16 * M), 1, N);

  // Pass 1: row log-sum-exp (complete per strip), column log-sum-exp (online).
  at::Tensor row_lse = at::empty({N}, a.options());
  at::Tensor col_max = at::full({M}, -INFINITY, a.options());
  at::Tensor col_sum = at::zeros({M}, a.options());
  for (int64_t r0 = 0; r0 < N; r0 += rows) {
    const int64_t n = std::min(rows, N - r0);
    at::Tensor s = at::mm(a.narrow(0, r0, n), bt);
    row_lse.narrow(0, r0, n).copy_(at::logsumexp(s, {1}));
    at::Tensor bmax = std::get<0>(s.max(0));
    at::Tensor nmax = at::maximum(col_max, bmax);
    col_sum = col_sum * (col_max - nmax).exp() + (s - nmax).exp_().sum(0);
    col_max = nmax;
  }
  at::Tensor col_lse = col_max + col_sum.log();

  // Pass 2: P = softmax over rows * softmax over columns, with fused maxima.
  at::Tensor row_best = at::empty({N}, a.options());
  at::Tensor row_arg = at::empty({N}, lopt);
  at::Tensor col_best = at::full({M}, -1.0, a.options());
  at::Tensor col_arg = at::zeros({M}, lopt);
  for (int64_t r0 = 0; r0 < N; r0 += rows) {
    const int64_t n = std::min(rows, N - r0);
    at::Tensor s = at::mm(a.narrow(0, r0, n), bt);
    at::Tensor p = (s - col_lse.unsqueeze(0)).exp_().mul_((s - row_lse.narrow(0, r0, n).unsqueeze(1)).exp_());
    auto [rv, ri] = p.max(1);
    row_best.narrow(0, r0, n).copy_(rv);
    row_arg.narrow(0, r0, n).copy_(ri);
    auto [cv, ci] = p.max(0);
    at::Tensor better = cv > col_best;  // strict: earlier rows win ties, like argmax
    col_best = at::where(better, cv, col_best);
    col_arg = at::where(better, ci + r0, col_arg);
  }
  at::Tensor ia = at::arange(N, lopt);
  at::Tensor mutual = (col_arg.index_select(0, row_arg) == ia).logical_and_(row_best > o.threshold);
  at::Tensor i = ia.masked_select(mutual);
  out.indices = at::stack({i, row_arg.masked_select(mutual)}, 1);
  out.probabilities = row_best.masked_select(mutual);
  return out;
}

}  // namespace dedode::feature
