// VGG19-BN encoder: torchvision's vgg19_bn().features[:40] (official DeDoDe/encoder.py,
// classes VGG19 / VGG). Module names equal the official keys: "layers.<i>.weight", ...
// The forward pass returns the feature maps taken just before each of the four max-pools
// (indices 6, 13, 26, 39), i.e. at strides 1, 2, 4, 8 with 64, 128, 256, 512 channels.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/pimpl.h>

#include <array>
#include <vector>

namespace dedode::models {

class VGG19Impl : public torch::nn::Module {
 public:
  // widths: channels of the four stages (64, 128, 256, 512 for torchvision's VGG19-BN;
  // smaller for the tiny test preset). Layer indices do not depend on them.
  explicit VGG19Impl(const std::array<int, 4>& widths = {64, 128, 256, 512});
  // x: (B, 3, H, W) normalised images. Returns 4 feature maps (strides 1, 2, 4, 8).
  std::vector<at::Tensor> forward(const at::Tensor& x);

  torch::nn::ModuleList layers{nullptr};
  // Training: each stage (the layers between two max-pools) is checkpointed when grad mode
  // is on (models/grad_checkpoint.h); off by default.
  bool gradient_checkpointing = false;

 private:
  // Layers [begin, end) on x (no max-pool among them).
  at::Tensor RunLayers(size_t begin, size_t end, at::Tensor x);
  // Per layer: 'c' conv, 'b' batch norm, 'r' relu, 'm' max-pool.
  std::vector<char> kinds_;
};
TORCH_MODULE(VGG19);

// Channels of the VGG feature at each stride (1, 2, 4, 8).
constexpr int kVggChannels[4] = {64, 128, 256, 512};

}  // namespace dedode::models
