// Fused per-strip passes of the blocked dual-softmax matcher (feature/matcher.cc) on CPU:
// each reads a strip of similarities once, instead of materialising exp(), shifted copies
// and separate row / column reductions (several passes over a strip that is far larger
// than the caches). AVX-512 only; callers fall back to tensor ops where Available() is
// false.
#pragma once

#include <ATen/core/Tensor.h>

namespace dedode::kernels {

// True where the fused kernels run (x86-64 CPU with AVX-512F).
bool DualSoftmaxKernelsAvailable();

// s: (n, M) float32 contiguous CPU. row_sum (n) = sum_j exp(s_ij - shift); col_sum (M) +=
// sum_i exp(s_ij - shift). shift must be >= max(s) (exp arguments <= 0) and
// shift - min(s) < 87 (no underflow to 0 of whole rows); exp has ~2e-7 relative error.
void StripExpSums(const at::Tensor& s, float shift, at::Tensor& row_sum, at::Tensor& col_sum);

// s: (n, M) float32 contiguous CPU, strip of rows [row0, row0 + n). Writes row_arg (n) =
// argmax_j (s_ij - half_col_j) (first index on ties) and updates, per column j, col_best_j
// / col_arg_j with max_i (s_ij - half_row_i) where strictly greater (earlier rows win ties,
// as argmax over the whole column). half_row: (n) for this strip.
void StripArgmax(const at::Tensor& s, const at::Tensor& half_col, const at::Tensor& half_row, int64_t row0,
                 at::Tensor& row_arg, at::Tensor& col_best, at::Tensor& col_arg);

}  // namespace dedode::kernels
