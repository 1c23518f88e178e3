// DeDoDe detector (official DeDoDe/detectors/dedode_detector.py, DeDoDeDetector):
// VGG19-BN encoder + ConvRefiner decoder, one keypoint logit per pixel, decoded coarse to
// fine with bicubic upsampling of the logits. Registered names equal the official
// state_dict keys ("encoder.layers.*", "decoder.layers.<scale>.*").
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/pimpl.h>

#include <string>

#include "dedode/io/checkpoint.h"
#include "dedode/models/conv_refiner.h"
#include "dedode/models/presets.h"
#include "dedode/models/vgg.h"

namespace dedode::models {

class DeDoDeDetectorImpl : public torch::nn::Module {
 public:
  explicit DeDoDeDetectorImpl(const DecoderConfig& config = DetectorLConfig());
  // images: (B, 3, H, W) ImageNet-normalised, H, W >= 8. Returns keypoint logits (B, 1, H, W).
  at::Tensor forward(const at::Tensor& images);
  const DecoderConfig& config() const { return config_; }

  VGG19 encoder{nullptr};
  Decoder decoder{nullptr};

 private:
  DecoderConfig config_;
};
TORCH_MODULE(DeDoDeDetector);

// Builds a detector whose architecture is read from the checkpoint (L or B, or any
// compatible variant), loads it strictly and puts it in eval mode. Errors name the file
// and, when the file is another kind of DeDoDe checkpoint, say which.
DeDoDeDetector LoadDetector(const std::string& path);
DeDoDeDetector LoadDetector(const io::StateDict& sd);

// Checks an image batch at a public entry: 4-D, 3 channels, float, sides >= 8.
void CheckImageBatch(const at::Tensor& images, const char* where);

}  // namespace dedode::models
