#include "dedode/models/descriptor.h"

#include <ATen/ATen.h>

#include <stdexcept>

#include "dedode/models/detector.h"
#include "dedode/models/state_dict.h"

namespace dedode::models {

DeDoDeDescriptorImpl::DeDoDeDescriptorImpl(const DecoderConfig& config) : config_(config) {
  if (config.num_prototypes < 2)
    throw std::invalid_argument("descriptor decoder must have num_prototypes >= 2");
  for (const auto& l : config.levels)
    if (l.scale == "14")
      throw std::invalid_argument("descriptor G (DINOv2 level) is not supported by this build");
  encoder = register_module("encoder", VGG19());
  decoder = register_module("decoder", Decoder(config.levels, config.num_prototypes));
}

at::Tensor DeDoDeDescriptorImpl::forward(const at::Tensor& images) {
  CheckImageBatch(images, "DeDoDeDescriptor");
  return DecodeCoarseToFine(*decoder, encoder->forward(images), UpsampleMode::kBilinear);
}

DeDoDeDescriptor LoadDescriptor(const io::StateDict& sd) {
  const std::string kind = GuessCheckpointKind(sd);
  if (kind == "descriptor_G")
    throw std::runtime_error(sd.source + ": descriptor G checkpoints are not supported yet (issue #6)");
  if (kind != "descriptor_B")
    throw std::runtime_error(sd.source + ": this is not a DeDoDe descriptor checkpoint (its keys look like " +
                             (kind == "unknown" ? std::string("no DeDoDe model") : "a " + kind) + ")");
  DeDoDeDescriptor desc(DecoderConfigFromStateDict(sd));
  LoadStateDictStrict(*desc, sd, "a DeDoDe descriptor");
  desc->eval();
  return desc;
}

DeDoDeDescriptor LoadDescriptor(const std::string& path) { return LoadDescriptor(io::LoadStateDict(path)); }

}  // namespace dedode::models
