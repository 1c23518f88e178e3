// A @ B^T for float32 2-D tensors. On CPU with oneDNN it runs as a 1x1 convolution over
// an N x 1 "image" (oneDNN's GEMM path: ~360 GFLOP/s here vs ~75 for Debian's OpenBLAS
// with OPENBLAS_CORETYPE=Haswell); elsewhere at::mm.
#pragma once

#include <ATen/core/Tensor.h>

namespace dedode::kernels {

// a: (N, D), b: (M, D), both float32 on the same device. Returns (N, M) contiguous.
at::Tensor MatMulNT(const at::Tensor& a, const at::Tensor& b);

}  // namespace dedode::kernels
