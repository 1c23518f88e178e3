// Depthwise k x k convolution (stride 1, zero padding k/2) on channels-last (NHWC) CPU
// tensors with fused bias and optional ReLU: the hot loop of the ConvRefiner's hidden
// blocks. oneDNN runs this shape at ~6 GFLOP/s on our CPUs; this kernel vectorises over
// 16-channel slices packed into an L1-resident ring of rows and, with AVX-512,
// register-blocks 16 output pixels per slice.
#pragma once

#include <ATen/core/Tensor.h>

namespace dedode::kernels {

// x: (B, C, H, W) in channels-last memory format, float32 or bfloat16; weight: (C, 1, k, k)
// float32; bias: (C,) float32. Returns a channels-last tensor of x's dtype:
// relu?(depthwise_conv(x, weight) + bias). k must be odd and at most 7.
// True where bfloat16 runs through the AVX-512 kernel (widened to fp32 while packing) and is
// then faster than float32; elsewhere the portable kernel runs it, no faster than fp32.
bool DepthwiseHasFastBf16();

at::Tensor DepthwiseConvNhwc(const at::Tensor& x, const at::Tensor& weight, const at::Tensor& bias, bool relu);

}  // namespace dedode::kernels
