// Inference engine for the DeDoDe networks (detector, descriptors B and G), built from a
// loaded module: BatchNorm folded into the preceding convolutions at build time, the
// residual 1/1.4 folded into out_conv, channels-last (NHWC) activations through oneDNN
// convolutions, an NHWC depthwise kernel with fused bias + ReLU on CPU, optional
// bfloat16 (CPU/CUDA) or float16 (CUDA) weights and activations. Same maths as the
// module forward (models/detector.h, descriptor.h); fp32 output agrees to ~1e-5.
#pragma once

#include <ATen/core/Tensor.h>

#include <string>
#include <vector>

#include "dedode/kernels/onednn_vgg.h"
#include "dedode/models/conv_refiner.h"
#include "dedode/models/descriptor.h"
#include "dedode/models/detector.h"
#include "dedode/models/precision.h"
#include "dedode/models/stage_times.h"

namespace dedode::models {

// What kAuto becomes on this device (kWinograd on CPUs where oneDNN has fp32 Winograd
// kernels, else kDirect; others unchanged), for every precision: the one rule FusedNet
// builds by, also part of the eval feature-cache key.
EncoderConv ResolveEncoderConv(Precision precision, EncoderConv encoder, const c10::Device& device);

class FusedNet {
 public:
  FusedNet() = default;
  static FusedNet FromDetector(DeDoDeDetectorImpl& detector, Precision precision, const c10::Device& device,
                               EncoderConv encoder = EncoderConv::kAuto);
  static FusedNet FromDescriptor(DeDoDeDescriptorImpl& descriptor, Precision precision, const c10::Device& device,
                                 EncoderConv encoder = EncoderConv::kAuto);

  // images: (B, 3, H, W) normalised float. Returns (B, num_prototypes, H, W) float32 in
  // channels-last memory format (logits for the detector, the description grid for the
  // descriptor); feature::SampleDescriptions reads it without a layout copy.
  at::Tensor Forward(const at::Tensor& images, StageTimes* times = nullptr) const;
  // Descriptors only: descriptions at normalised keypoints (B, K, 2) (grid_sample
  // convention, see kernels/bilinear_taps.h), (B, K, D) float32, equal to sampling
  // Forward's grid but without building it (the last level is sampled before its 1x1
  // output conv and across the upsampling from the level before): saves the
  // D x H x W float grid (630 MB for B at 784x784) and its accumulation.
  at::Tensor Describe(const at::Tensor& images, const at::Tensor& keypoints, StageTimes* times = nullptr) const;
  bool defined() const { return !levels_.empty(); }
  Precision precision() const { return precision_; }
  // What runs where at an input size, e.g. "encoder fp32 oneDNN (conv 0-11 winograd (...)); decoder bf16".
  std::string EngineSummary(int64_t height, int64_t width) const;
  // Decoder levels whose context enters the next level through the fold (Level::context_folded).
  int FoldedContextLevels() const;
  // Multiply-accumulate count x 2 of all convolutions for an H x W input.
  double ConvFlops(int64_t height, int64_t width) const;

 private:
  struct Conv {
    at::Tensor weight, bias;  // folded, channels-last, compute dtype (depthwise: float32)
    int kernel = 1, groups = 1;
  };
  struct Level {
    std::string scale;
    Conv block1_feat, block1_ctx;  // block1's first conv split by input: features | context
    Conv block1_b;
    Conv out_proto, out_context;                // out_conv split: the prototypes' rows and the context's
    // context_folded: the next level's block1_ctx composed with out_context (W_c W_o, bias
    // W_c b_o), run here at this level's resolution before the bilinear upsampling (which
    // commutes with 1x1 convolutions and keeps constants): the next level then adds the
    // upsampled result to block1_feat's output instead of running block1_ctx at 4x the pixels.
    Conv context_next;
    bool context_folded = false;
    std::vector<std::pair<Conv, Conv>> hidden;  // (depthwise + BN + ReLU, 1x1)
    bool residual = true;
  };
  std::vector<Conv> vgg_;         // the VGG convs (+BN, ReLU)
  bool first_conv_fp32_ = false;  // reduced precision: vgg_[0] is fp32, run on the fp32 image (see .cc)
  kernels::OneDnnVgg winograd_;   // EncoderConv::kWinograd: the whole encoder (vgg_ then holds its fp32 weights)
  std::vector<int> pool_after_;   // indices into vgg_ after which a 2x2 max-pool follows
  std::vector<Level> levels_;
  int num_prototypes_ = 1;
  UpsampleMode mode_ = UpsampleMode::kBilinear;
  Precision precision_ = Precision::kFloat32;
  at::ScalarType decoder_dtype_ = at::kFloat;  // bf16 on CPU only with the fast depthwise kernel
  DinoV2 dino_{nullptr};                       // descriptor G: the frozen ViT
  c10::Device device_{c10::kCPU};

  at::Tensor Run(const at::Tensor& images, const at::Tensor* keypoints, StageTimes* times) const;
  at::Tensor RunConv(const at::Tensor& x, const Conv& c, bool relu) const;
  std::vector<at::Tensor> Encode(const at::Tensor& x) const;
  static FusedNet Build(VGG19Impl& vgg, DecoderImpl& decoder, UpsampleMode mode, Precision p, const c10::Device& d,
                        EncoderConv encoder);
};

}  // namespace dedode::models
