#include "dedode/models/presets.h"

#include <algorithm>
#include <stdexcept>

namespace dedode::models {
namespace {

DecoderLevel Level(const char* scale, int in, int hidden, int out, int blocks) {
  DecoderLevel l;
  l.scale = scale;
  l.refiner.in_dim = in;
  l.refiner.hidden_dim = hidden;
  l.refiner.out_dim = out;
  l.refiner.hidden_blocks = blocks;
  return l;
}

bool StartsWith(const std::string& s, const std::string& p) { return s.compare(0, p.size(), p) == 0; }

}  // namespace

DecoderConfig DetectorLConfig() {
  return {"detector_L",
          {Level("8", 512, 512, 256 + 1, 8), Level("4", 256 + 256, 256, 128 + 1, 8),
           Level("2", 128 + 128, 128, 64 + 1, 8), Level("1", 64 + 64, 64, 1 + 1, 8)},
          1};
}

DecoderConfig DetectorBConfig() {
  return {"detector_B",
          {Level("8", 512, 512, 256 + 1, 5), Level("4", 256 + 256, 256, 128 + 1, 5),
           Level("2", 128 + 128, 64, 32 + 1, 5), Level("1", 64 + 32, 32, 1 + 1, 5)},
          1};
}

namespace {

DecoderConfig CompactConfig(const char* name, const std::array<int, 4>& w, int blocks, int prototypes) {
  for (int v : w)
    if (v < 1) throw std::invalid_argument("compact preset: encoder widths must be >= 1");
  if (blocks < 0) throw std::invalid_argument("compact preset: hidden_blocks must be >= 0");
  if (prototypes < 1) throw std::invalid_argument("compact preset: the output dimension must be >= 1");
  DecoderConfig c{
      name,
      {Level("8", w[3], w[3], w[2] + prototypes, blocks), Level("4", 2 * w[2], w[2], w[1] + prototypes, blocks),
       Level("2", 2 * w[1], w[1], w[0] + prototypes, blocks),
       Level("1", 2 * w[0], std::max(w[0], 16), 1 + prototypes, blocks)},
      prototypes};
  c.encoder_widths = w;
  return c;
}

}  // namespace

DecoderConfig CompactDetectorConfig(const std::array<int, 4>& widths, int hidden_blocks) {
  return CompactConfig("detector_compact", widths, hidden_blocks, 1);
}

DecoderConfig CompactDescriptorConfig(const std::array<int, 4>& widths, int hidden_blocks, int dim) {
  if (dim < 2) throw std::invalid_argument("compact descriptor: dim must be >= 2, got " + std::to_string(dim));
  return CompactConfig("descriptor_compact", widths, hidden_blocks, dim);
}

DecoderConfig DetectorTinyConfig() { return CompactConfig("detector_tiny", {8, 16, 32, 64}, 2, 1); }
DecoderConfig DetectorSConfig() { return CompactConfig("detector_S", {16, 32, 64, 128}, 3, 1); }
DecoderConfig DescriptorTinyConfig() { return CompactConfig("descriptor_tiny", {8, 16, 32, 64}, 2, 32); }
DecoderConfig DescriptorSConfig() { return CompactConfig("descriptor_S", {16, 32, 64, 128}, 3, 128); }

DecoderConfig DescriptorBConfig() {
  return {"descriptor_B",
          {Level("8", 512, 512, 256 + 256, 5), Level("4", 256 + 256, 256, 128 + 256, 5),
           Level("2", 128 + 128, 64, 32 + 256, 5), Level("1", 64 + 32, 32, 1 + 256, 5)},
          256};
}

DecoderConfig DescriptorGConfig() {
  return {"descriptor_G",
          {Level("14", 1024, 768, 512 + 256, 5), Level("8", 512 + 512, 512, 256 + 256, 5),
           Level("4", 256 + 256, 256, 128 + 256, 5), Level("2", 128 + 128, 64, 32 + 256, 5),
           Level("1", 64 + 32, 32, 1 + 256, 5)},
          256};
}

DecoderConfig DecoderConfigFromStateDict(const io::StateDict& sd) {
  DecoderConfig cfg;
  cfg.name = "from_checkpoint";
  auto need = [&](const std::string& key, int64_t dims) -> const at::Tensor& {
    const at::Tensor* t = sd.Find(key);
    if (!t) throw std::runtime_error(sd.source + ": missing key '" + key + "' (not a DeDoDe model?)");
    if (t->dim() != dims)
      throw std::runtime_error(sd.source + ": key '" + key + "' has " + std::to_string(t->dim()) +
                               " dimensions, expected " + std::to_string(dims));
    return *t;
  };
  for (const char* scale : {"14", "8", "4", "2", "1"}) {
    const std::string p = std::string("decoder.layers.") + scale + ".";
    if (!sd.Contains(p + "block1.0.weight")) continue;
    DecoderLevel l;
    l.scale = scale;
    const at::Tensor& w1 = need(p + "block1.0.weight", 4);
    l.refiner.in_dim = int(w1.size(1));
    l.refiner.hidden_dim = int(w1.size(0));
    l.refiner.out_dim = int(need(p + "out_conv.weight", 4).size(0));
    int blocks = 0;
    while (sd.Contains(p + "hidden_blocks." + std::to_string(blocks) + ".0.weight")) ++blocks;
    l.refiner.hidden_blocks = blocks;
    if (blocks > 0) l.refiner.kernel_size = int(need(p + "hidden_blocks.0.0.weight", 4).size(3));
    cfg.levels.push_back(l);
  }
  if (cfg.levels.size() < 2)
    throw std::runtime_error(sd.source + ": no DeDoDe decoder levels ('decoder.layers.<scale>.*') found");
  // The context that level i hands to level i+1 is (next in_dim - next feature channels);
  // the remaining output channels of level 0 are the prototypes.
  // VGG stage widths from the first conv of each stage (layers 0, 7, 14, 27), if present.
  const int first_conv[4] = {0, 7, 14, 27};
  for (int s = 0; s < 4; ++s) {
    // B and detectors: "encoder.layers.*"; G: "encoder.vgg.layers.*" (official VGG_DINOv2).
    const at::Tensor* t = sd.Find("encoder.layers." + std::to_string(first_conv[s]) + ".weight");
    if (!t) t = sd.Find("encoder.vgg.layers." + std::to_string(first_conv[s]) + ".weight");
    if (t && t->dim() == 4) cfg.encoder_widths[size_t(s)] = int(t->size(0));
  }
  const auto feat_channels = [&](const std::string& scale) {
    const auto& w = cfg.encoder_widths;
    // The coarsest level has no context: its input is the DINOv2 map itself.
    return scale == "14"  ? cfg.levels[0].refiner.in_dim
           : scale == "8" ? w[3]
           : scale == "4" ? w[2]
           : scale == "2" ? w[1]
                          : w[0];
  };
  const int context = cfg.levels[1].refiner.in_dim - feat_channels(cfg.levels[1].scale);
  cfg.num_prototypes = cfg.levels[0].refiner.out_dim - context;
  if (cfg.num_prototypes <= 0) throw std::runtime_error(sd.source + ": inconsistent decoder channel counts");
  return cfg;
}

std::string GuessCheckpointKind(const io::StateDict& sd) {
  bool decoder = false, vgg_plain = false, vgg_nested = false, dino = false, tv_vgg = false;
  for (const auto& [k, t] : sd.entries) {
    decoder |= StartsWith(k, "decoder.layers.");
    vgg_plain |= StartsWith(k, "encoder.layers.");
    vgg_nested |= StartsWith(k, "encoder.vgg.layers.");
    dino |= k == "patch_embed.proj.weight" || k == "pos_embed";
    tv_vgg |= StartsWith(k, "features.") || StartsWith(k, "classifier.");
  }
  if (dino) return "dinov2";
  if (tv_vgg && !decoder) return "vgg19_bn";
  if (!decoder) return "unknown";
  try {
    const DecoderConfig cfg = DecoderConfigFromStateDict(sd);
    if (cfg.num_prototypes == 1 && vgg_plain) return "detector";
    if (cfg.num_prototypes > 1 && vgg_nested) return "descriptor_G";
    if (cfg.num_prototypes > 1 && vgg_plain) return "descriptor_B";
  } catch (const std::exception&) {}
  return "unknown";
}

}  // namespace dedode::models
