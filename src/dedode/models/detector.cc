#include "dedode/models/detector.h"

#include <ATen/ATen.h>

#include <stdexcept>

#include "dedode/models/state_dict.h"

namespace dedode::models {

void CheckImageBatch(const at::Tensor& images, const char* where) {
  if (!images.defined()) throw std::invalid_argument(std::string(where) + ": undefined image tensor");
  if (images.dim() != 4 || images.size(1) != 3)
    throw std::invalid_argument(std::string(where) + ": expected images of shape (B, 3, H, W), got " +
                                ShapeString(images.sizes()));
  if (images.size(0) < 1 || images.size(2) < 8 || images.size(3) < 8)
    throw std::invalid_argument(std::string(where) + ": images must be at least 8x8, got " +
                                ShapeString(images.sizes()));
  if (!at::isFloatingType(images.scalar_type()))
    throw std::invalid_argument(std::string(where) + ": images must be floating point");
}

DeDoDeDetectorImpl::DeDoDeDetectorImpl(const DecoderConfig& config) : config_(config) {
  if (config.num_prototypes != 1)
    throw std::invalid_argument("detector decoder must have num_prototypes = 1, got " +
                                std::to_string(config.num_prototypes));
  for (const auto& l : config.levels)
    if (l.scale == "14") throw std::invalid_argument("detector decoder cannot have a DINOv2 level");
  encoder = register_module("encoder", VGG19(config.encoder_widths));
  decoder = register_module("decoder", Decoder(config.levels, config.num_prototypes));
}

at::Tensor DeDoDeDetectorImpl::forward(const at::Tensor& images) {
  CheckImageBatch(images, "DeDoDeDetector");
  return DecodeCoarseToFine(*decoder, encoder->forward(images), UpsampleMode::kBicubic);
}

DeDoDeDetector LoadDetector(const io::StateDict& sd) {
  const std::string kind = GuessCheckpointKind(sd);
  if (kind != "detector")
    throw std::runtime_error(sd.source + ": this is not a DeDoDe detector checkpoint (its keys look like " +
                             (kind == "unknown" ? std::string("no DeDoDe model") : "a " + kind) + ")");
  DeDoDeDetector det(DecoderConfigFromStateDict(sd));
  LoadStateDictStrict(*det, sd, "a DeDoDe detector");
  det->eval();
  return det;
}

DeDoDeDetector LoadDetector(const std::string& path) { return LoadDetector(io::LoadStateDict(path)); }

}  // namespace dedode::models
