#include "dedode/util/weights.h"

#include <cstdlib>
#include <filesystem>
#include <stdexcept>

namespace dedode::util {

const std::vector<OfficialWeights>& OfficialWeightsList() {
  static const std::vector<OfficialWeights> kList = {
      {"dedode_detector_L_v2.pth", "DeDoDe v2 detector L",
       "https://github.com/Parskatt/DeDoDe/releases/download/v2/dedode_detector_L_v2.pth"},
      {"dedode_detector_L.pth", "DeDoDe v1 detector L",
       "https://github.com/Parskatt/DeDoDe/releases/download/dedode_pretrained_models/dedode_detector_L.pth"},
      {"dedode_descriptor_B.pth", "DeDoDe descriptor B",
       "https://github.com/Parskatt/DeDoDe/releases/download/dedode_pretrained_models/dedode_descriptor_B.pth"},
      {"dedode_descriptor_G.pth", "DeDoDe descriptor G",
       "https://github.com/Parskatt/DeDoDe/releases/download/dedode_pretrained_models/dedode_descriptor_G.pth"},
      {"dinov2_vitl14_pretrain.pth", "DINOv2 ViT-L/14",
       "https://dl.fbaipublicfiles.com/dinov2/dinov2_vitl14/dinov2_vitl14_pretrain.pth"},
      {"vgg19_bn-c79401a0.pth", "torchvision ImageNet VGG19-BN",
       "https://download.pytorch.org/models/vgg19_bn-c79401a0.pth"},
  };
  return kList;
}

std::string ResolveWeights(const std::string& name_or_path) {
  namespace fs = std::filesystem;
  if (name_or_path.empty()) throw std::runtime_error("no weights file given");
  std::error_code ec;
  if (fs::is_regular_file(name_or_path, ec)) return name_or_path;
  if (fs::exists(name_or_path, ec))
    throw std::runtime_error(name_or_path + ": exists but is not a regular file");
  std::vector<std::string> searched{name_or_path};
  const fs::path p(name_or_path);
  if (!p.has_parent_path()) {
    std::vector<fs::path> dirs;
    if (const char* d = std::getenv("DEDODE_WEIGHTS_DIR"); d && *d) dirs.emplace_back(d);
    if (const char* h = std::getenv("HOME"); h && *h) dirs.emplace_back(fs::path(h) / ".cache" / "dedode");
    for (const auto& d : dirs) {
      const fs::path c = d / p;
      if (fs::is_regular_file(c, ec)) return c.string();
      searched.push_back(c.string());
    }
  }
  std::string msg = "weights file '" + name_or_path + "' not found; searched:";
  for (const auto& s : searched) msg += "\n  " + s;
  for (const auto& w : OfficialWeightsList())
    if (p.filename() == w.file)
      msg += std::string("\nThis is the official ") + w.what + " file; download it from\n  " + w.url +
             "\ninto $DEDODE_WEIGHTS_DIR or ~/.cache/dedode/";
  throw std::runtime_error(msg);
}

}  // namespace dedode::util
