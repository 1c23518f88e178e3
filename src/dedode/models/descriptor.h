// DeDoDe descriptor B (official DeDoDe/descriptors/dedode_descriptor.py, DeDoDeDescriptor
// with the dedode_descriptor_B preset): VGG19-BN encoder + ConvRefiner decoder producing a
// dense 256-d description grid at full resolution, decoded coarse to fine with bilinear
// upsampling. Registered names equal the official state_dict keys.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/pimpl.h>

#include <string>

#include "dedode/io/checkpoint.h"
#include "dedode/models/conv_refiner.h"
#include "dedode/models/presets.h"
#include "dedode/models/vgg.h"

namespace dedode::models {

class DeDoDeDescriptorImpl : public torch::nn::Module {
 public:
  explicit DeDoDeDescriptorImpl(const DecoderConfig& config = DescriptorBConfig());
  // images: (B, 3, H, W) normalised. Returns the description grid (B, D, H, W).
  at::Tensor forward(const at::Tensor& images);
  const DecoderConfig& config() const { return config_; }
  int dim() const { return config_.num_prototypes; }

  VGG19 encoder{nullptr};
  Decoder decoder{nullptr};

 private:
  DecoderConfig config_;
};
TORCH_MODULE(DeDoDeDescriptor);

// Builds a descriptor from a checkpoint's shapes, loads strictly, eval mode.
DeDoDeDescriptor LoadDescriptor(const std::string& path);
DeDoDeDescriptor LoadDescriptor(const io::StateDict& sd);

}  // namespace dedode::models
