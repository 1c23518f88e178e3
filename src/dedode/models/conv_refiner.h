// ConvRefiner and Decoder (official DeDoDe/decoder.py).
// ConvRefiner: block1 = Conv1x1 -> BN -> ReLU -> Conv1x1; hidden_blocks = N x
// (depthwise Conv5x5 -> BN -> ReLU -> Conv1x1); residual (x + x0) / 1.4; out_conv 1x1.
// Decoder: a ModuleDict "layers" of ConvRefiners keyed by scale ("8", "4", "2", "1";
// "14" for DINOv2 features); output channels [0, num_prototypes) are logits / descriptor
// deltas, the rest is context passed to the next finer level.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/moduledict.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/pimpl.h>

#include <string>
#include <utility>
#include <vector>

namespace dedode::models {

struct ConvRefinerOptions {
  int in_dim = 6;         // input channels (features + context)
  int hidden_dim = 16;    // width of the hidden blocks
  int out_dim = 2;        // num_prototypes + context channels
  int hidden_blocks = 5;  // number of depthwise blocks (5 for B, 8 for detector L)
  int kernel_size = 5;    // depthwise kernel size
  bool residual = true;   // x = (hidden(x0) + x0) / 1.4
  void Check() const;     // throws std::invalid_argument naming the bad option
};

class ConvRefinerImpl : public torch::nn::Module {
 public:
  explicit ConvRefinerImpl(const ConvRefinerOptions& options);
  at::Tensor forward(const at::Tensor& x);
  const ConvRefinerOptions& options() const { return options_; }

  torch::nn::Sequential block1{nullptr};
  torch::nn::ModuleList hidden_blocks{nullptr};  // of Sequential blocks (names "<i>.<j>")
  torch::nn::Conv2d out_conv{nullptr};
  // Training: each block is checkpointed when grad mode is on (models/grad_checkpoint.h).
  bool gradient_checkpointing = false;

 private:
  ConvRefinerOptions options_;
  std::vector<torch::nn::Sequential> blocks_;
};
TORCH_MODULE(ConvRefiner);

// One decoder level: the scale key and its refiner options.
struct DecoderLevel {
  std::string scale;           // "14", "8", "4", "2", "1"
  ConvRefinerOptions refiner;  // options of this level's ConvRefiner
};

class DecoderImpl : public torch::nn::Module {
 public:
  DecoderImpl(const std::vector<DecoderLevel>& levels, int num_prototypes);
  // Runs the level `index` (0 = coarsest) on cat(features, context).
  // Returns (logits: num_prototypes channels, context: the rest).
  std::pair<at::Tensor, at::Tensor> forward(const at::Tensor& features, const at::Tensor& context, size_t index);
  size_t num_levels() const { return refiners_.size(); }
  const std::vector<DecoderLevel>& levels() const { return levels_; }
  int num_prototypes() const { return num_prototypes_; }

  torch::nn::ModuleDict layers{nullptr};

 private:
  std::vector<DecoderLevel> levels_;
  std::vector<ConvRefiner> refiners_;
  int num_prototypes_;
};
TORCH_MODULE(Decoder);

// How the running logits / descriptions are upsampled between levels (align_corners=False).
enum class UpsampleMode { kBicubic, kBilinear };

// The coarse-to-fine loop of the official DeDoDeDetector / DeDoDeDescriptor.forward:
// `features` are the encoder outputs ordered fine to coarse (VGG strides 1, 2, 4, 8, then
// optionally DINOv2 stride 14); decoder level i runs on features[n-1-i] plus the context
// of level i-1; the summed outputs and the context are resized to the next finer feature
// size after each level (outputs with `mode`, context always bilinear).
at::Tensor DecodeCoarseToFine(DecoderImpl& decoder, const std::vector<at::Tensor>& features, UpsampleMode mode);

}  // namespace dedode::models
