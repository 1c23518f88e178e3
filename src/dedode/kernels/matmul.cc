#include "dedode/kernels/matmul.h"

#include <ATen/ATen.h>

#include <stdexcept>

namespace dedode::kernels {

at::Tensor MatMulNT(const at::Tensor& a, const at::Tensor& b) {
  if (a.dim() != 2 || b.dim() != 2 || a.size(1) != b.size(1))
    throw std::invalid_argument("MatMulNT: expected (N, D) and (M, D)");
  if (a.device().is_cpu() && at::hasMKLDNN() && a.scalar_type() == at::kFloat && a.size(0) > 0 && b.size(0) > 0) {
    const int64_t N = a.size(0), M = b.size(0), D = a.size(1);
    const at::Tensor x = a.contiguous().view({1, N, 1, D}).permute({0, 3, 1, 2});  // NHWC data, NCHW view
    const at::Tensor w = b.contiguous().view({M, D, 1, 1});                        // (M, D, 1, 1) is NHWC too
    return at::conv2d(x, w).permute({0, 2, 3, 1}).reshape({N, M});
  }
  return at::mm(a, b.t());
}

}  // namespace dedode::kernels
