// Architecture presets of the official model zoo (DeDoDe/model_zoo/dedode_models.py) and
// recovery of a decoder's architecture from checkpoint shapes.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "dedode/io/checkpoint.h"
#include "dedode/models/conv_refiner.h"

namespace dedode::models {

struct DecoderConfig {
  std::string name;                                         // preset name, e.g. "detector_L"
  std::vector<DecoderLevel> levels;                         // coarsest first
  int num_prototypes = 1;                                   // 1 for detectors, 256 for descriptors
  std::array<int, 4> encoder_widths = {64, 128, 256, 512};  // VGG channels at strides 1, 2, 4, 8
};

DecoderConfig DetectorLConfig();  // dedode_detector_L (v1 and v2 share it)
DecoderConfig DetectorBConfig();  // dedode_detector_B
// Compact networks (ours, not official) with the official key layout and VGG19-BN layer
// structure but stage widths w = {w0, w1, w2, w3} (strides 1, 2, 4, 8): decoder level "8"
// runs w3 -> hidden w3 -> w2 context + P, "4" 2 w2 -> w2 -> w1 + P, "2" 2 w1 -> w1 -> w0 + P,
// "1" 2 w0 -> max(w0, 16) -> 1 + P, each with `hidden_blocks` depthwise blocks
// (P = 1 for a detector, the description dimension for a descriptor).
DecoderConfig CompactDetectorConfig(const std::array<int, 4>& widths, int hidden_blocks);
DecoderConfig CompactDescriptorConfig(const std::array<int, 4>& widths, int hidden_blocks, int dim);
// Compact presets: "tiny" (widths 8/16/32/64, 2 blocks; descriptor 32-d) for tests, and
// "S" (16/32/64/128, 3 blocks; descriptor 128-d), which trains at 256x256 on a 2-core CPU.
DecoderConfig DetectorTinyConfig();
DecoderConfig DetectorSConfig();
DecoderConfig DescriptorTinyConfig();
DecoderConfig DescriptorSConfig();
DecoderConfig DescriptorBConfig();  // dedode_descriptor_B
DecoderConfig DescriptorGConfig();  // dedode_descriptor_G (levels 14, 8, 4, 2, 1)

// Reads the decoder architecture from "decoder.layers.<scale>.*" shapes of a checkpoint.
// Throws naming the file if the keys do not describe a DeDoDe decoder.
DecoderConfig DecoderConfigFromStateDict(const io::StateDict& sd);

// What a checkpoint is, judged by its keys: "detector", "descriptor_B", "descriptor_G",
// "dinov2", "vgg19_bn" (torchvision classifier) or "unknown".
std::string GuessCheckpointKind(const io::StateDict& sd);

}  // namespace dedode::models
