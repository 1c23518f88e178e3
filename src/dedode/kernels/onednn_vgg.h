// The VGG19-BN encoder's convolution chain (3x3 conv + folded BN + ReLU, 2x2 max-pools)
// run directly through oneDNN on the CPU, so that the 3x3 convolutions can use oneDNN's
// float32 Winograd F(4x4, 3x3) kernels (ATen only asks oneDNN for direct convolutions).
// Activations stay in oneDNN's blocked layout from one layer to the next; only the feature
// maps handed to the decoder are written out as channels-last ATen tensors.
//
// Why: on our AVX-512 CPUs fp32 Winograd runs the 3x3 layers at 580-1060 direct-equivalent
// GFLOP/s, about as fast as bf16 direct convolution (710-770), with ~3e-7 relative error
// instead of bf16's ~1e-3 (docs/BENCHMARKS.md, "Inference speed" and "bf16 accuracy"). The random-weight VGG amplifies
// rounding in its early layers, so `--precision bf16` runs the encoder this way and keeps
// bf16 for the decoder (models/fused_net.h, EncoderConv).
//
// Needs the oneDNN headers at build time (Debian libdnnl-dev, the library Debian's libtorch
// links); without them OneDnnAvailable() is false and constructing a chain throws.
#pragma once

#include <ATen/core/Tensor.h>

#include <memory>
#include <string>
#include <vector>

namespace dedode::kernels {

// Built with oneDNN (DEDODE_HAVE_ONEDNN).
bool OneDnnAvailable();
// oneDNN has a float32 Winograd 3x3 kernel for this CPU (needs AVX-512; probed once).
bool OneDnnHasWinograd();

// Frees the scratchpad the chains share and keep between runs when the caching allocator
// is not installed (Winograd needs up to ~360 MiB at 784x784); the next Run allocates it
// again. With the caching allocator every Run takes its scratchpad from the cache.
void ReleaseOneDnnScratch();

struct OneDnnVggLayer {
  at::Tensor weight;     // (O, I, 3, 3) float32, BN folded in
  at::Tensor bias;       // (O,) float32
  bool feature = false;  // its ReLU output is a returned feature map, and a 2x2 / stride 2 max-pool (floor,
                         // as at::max_pool2d) follows unless it is the last layer (the VGG19 encoder's layout)
};

struct OneDnnVggOptions {
  bool winograd = true;  // Winograd where oneDNN implements the layer (all VGG layers on AVX-512); else direct
  at::ScalarType feature_dtype = at::kFloat;  // dtype of the returned feature maps (kFloat or kBFloat16)
  void Check() const;                         // throws std::invalid_argument naming the bad option
};

class OneDnnVgg {
 public:
  OneDnnVgg() = default;
  OneDnnVgg(std::vector<OneDnnVggLayer> layers, const OneDnnVggOptions& options);
  bool defined() const { return impl_ != nullptr; }
  // images: (B, C, H, W) float32 CPU, C = the first layer's input channels, H, W >= 1.
  // Returns the feature maps (B, O_i, H_i, W_i) in channels-last memory format and
  // options.feature_dtype, in layer order. Thread-safe; plans (primitives + reordered
  // weights) are cached per input shape.
  std::vector<at::Tensor> Run(const at::Tensor& images) const;
  // The algorithm and oneDNN implementation of each layer for an input shape, e.g.
  // "conv 0-11 winograd (jit_wino_4x3:avx512_core); scratch 345 MiB" (builds no plan).
  std::string Plan(int64_t batch, int64_t height, int64_t width) const;

 private:
  struct Impl;
  std::shared_ptr<Impl> impl_;
};

namespace internal {
// For tests: the largest |difference| between dedode's Winograd weight transform and
// oneDNN's own reorder for random (out, in, 3, 3) weights of a layer run on a side x side
// map, relative to the largest transformed weight. Negative when not comparable here: -1
// no Winograd kernel (or no oneDNN), -2 oneDNN picked a layout dedode does not write itself
// (e.g. its F(2x2, 3x3) kernel on small maps).
double WinogradWeightTransformError(int64_t out_channels, int64_t in_channels, int64_t side);
}  // namespace internal

}  // namespace dedode::kernels
