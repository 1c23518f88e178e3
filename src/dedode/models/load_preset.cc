#include "dedode/models/load_preset.h"

#include <filesystem>
#include <iostream>
#include <stdexcept>

#include "dedode/io/checkpoint.h"
#include "dedode/models/presets.h"
#include "dedode/models/download.h"
#include "dedode/models/weights.h"

namespace dedode::models {
namespace {

const char* KindName(NetworkKind kind) {
  return kind == NetworkKind::kDetector ? "detector" : kind == NetworkKind::kDescriptor ? "descriptor" : "LightGlue";
}

// A bundled file by its folders only; an error naming them when it is absent.
std::string BundledFile(const std::string& name) {
  const std::string path = models::FindBundledModel(name);
  if (path.empty()) {
    std::string msg = "the bundled model " + name + " was not found; searched:";
    for (const auto& d : models::BundledModelDirs()) msg += "\n  " + d + "/" + name;
    throw std::runtime_error(msg + "\n(set $DEDODE_MODELS_DIR to the repository's models/ folder)");
  }
  return path;
}

// S by its folders only.
std::string BundledModel(NetworkKind kind) {
  return BundledFile(kind == NetworkKind::kDetector     ? models::kBundledDetector
                     : kind == NetworkKind::kDescriptor ? models::kBundledDescriptor
                                                        : models::kBundledLightGlue);
}

// A file by name or path; with `download`, a missing official file is fetched first.
std::string Locate(const std::string& file, bool download) {
  if (download && models::FindOfficialWeights(file) && !std::filesystem::is_regular_file(file) &&
      models::FindWeights(file).empty())
    return models::DownloadOfficialWeights(file);
  return models::ResolveWeights(file);  // the same choice as without --download
}

}  // namespace

std::string ModelFileForAlias(const std::string& n, NetworkKind kind) {
  if (kind == NetworkKind::kLightGlue) {
    if (n == "dedodeb") return "dedodeb_lightglue.pth";
    if (n == "dedodeg") return "dedodeg_lightglue.pth";
    if (n == "S") return BundledModel(kind);
    return n;
  }
  if (n == "S") return BundledModel(kind);
  // S-upright: the upright descriptor with S's (one) detector.
  if (n == "S-upright")
    return kind == NetworkKind::kDetector ? BundledModel(kind) : BundledFile(models::kBundledUprightDescriptor);
  if (kind == NetworkKind::kDetector) {
    if (n == "L" || n == "L-v2" || n == "L-C4-v2") return "dedode_detector_L_v2.pth";
    if (n == "L-v1" || n == "L-upright") return "dedode_detector_L.pth";
    // Rotation-steerer detectors (kornia's names; georg-bn/rotation-steerers release-2).
    if (n == "L-C4") return "dedode_detector_C4.pth";
    if (n == "L-SO2") return "dedode_detector_SO2.pth";
    if (n == "B" || n == "G" || n == "B-C4" || n == "B-SO2" || n == "G-C4" || n == "G-SO2")
      throw std::invalid_argument("--detector " + n + ": " + n + " is a descriptor (use --descriptor)");
  } else {
    if (n == "B" || n == "B-upright") return "dedode_descriptor_B.pth";
    if (n == "G" || n == "G-upright") return "dedode_descriptor_G.pth";
    // Steerer-trained descriptors (setting C; feature/steerer.h DefaultSteererSpec).
    if (n == "B-C4") return "B_C4_Perm_descriptor_setting_C.pth";
    if (n == "B-SO2") return "B_SO2_Spread_descriptor_setting_C.pth";
    if (n == "G-C4") return "G_C4_Perm_descriptor_setting_C.pth";
    if (n == "G-SO2") return "G_SO2_Spread_descriptor_setting_C.pth";
    if (n == "L" || n == "L-v2" || n == "L-v1" || n == "L-upright" || n == "L-C4" || n == "L-SO2" || n == "L-C4-v2")
      throw std::invalid_argument("--descriptor " + n + ": " + n + " is a detector (use --detector)");
  }
  return n;
}

ResolvedModel ResolveModel(const std::string& name, NetworkKind kind, bool download) {
  if (name.empty()) throw std::invalid_argument(std::string("no ") + KindName(kind) + " named");
  ResolvedModel r;
  if (kind == NetworkKind::kLightGlue && name == "auto")
    throw std::invalid_argument("LightGlue 'auto' depends on the descriptor: use LoadLightGluePreset");
  if (name != "auto") {
    r.path = Locate(ModelFileForAlias(name, kind), download);
    return r;
  }
  const std::string official = ModelFileForAlias(kind == NetworkKind::kDetector ? "L" : "B", kind);
  if (download) {
    r.path = Locate(official, true);
    return r;
  }
  if (!models::FindWeights(official).empty()) {
    r.path = models::ResolveWeights(official);
    return r;
  }
  r.missing_official = official;
  r.path = BundledModel(kind);
  return r;
}

std::string FallbackNote(const ResolvedModel& det, const ResolvedModel& desc) {
  const bool d = !det.missing_official.empty(), s = !desc.missing_official.empty();
  if (!d && !s) return "";
  const std::string missing =
      d && s ? det.missing_official + ", " + desc.missing_official : det.missing_official + desc.missing_official;
  const std::string dir = std::filesystem::path(d ? det.path : desc.path).parent_path().string();
  return "dedode: official weights not found (" + missing + "); running the bundled compact model S as " +
         (d && s ? "detector and descriptor"
          : d    ? "detector"
                 : "descriptor") +
         " (" + dir +
         ", docs/MODEL.md). Official weights: https://github.com/Parskatt/DeDoDe/releases into "
         "$DEDODE_WEIGHTS_DIR or ~/.cache/dedode (or --download)";
}

std::string AutoMatcherFor(const std::string& descriptor) {
  const std::string lg = DefaultLightGlueFor(descriptor);
  if (lg == "S") return "lightglue";  // the bundled S ships with its LightGlue
  if (!lg.empty() && !models::FindWeights(ModelFileForAlias(lg, NetworkKind::kLightGlue)).empty()) return "lightglue";
  return "dual-softmax";
}

std::string DefaultLightGlueFor(const std::string& descriptor) {
  std::string file;
  try {
    file = std::filesystem::path(ModelFileForAlias(descriptor, NetworkKind::kDescriptor)).filename().string();
  } catch (const std::exception&) {
    return "";
  }
  if (file == "dedode_descriptor_B.pth") return "dedodeb";
  if (file == "dedode_descriptor_G.pth") return "dedodeg";
  if (file == models::kBundledDescriptor && !models::FindBundledModel(models::kBundledLightGlue).empty()) return "S";
  return "";
}

void PresetOptions::Check() const {
  if (dinov2_heads < 0) throw std::invalid_argument("DINOv2 heads must be >= 0, got " + std::to_string(dinov2_heads));
}

DeDoDeDetector LoadDetectorPreset(const std::string& name, const PresetOptions& o) {
  o.Check();
  const ResolvedModel r = ResolveModel(name, NetworkKind::kDetector, o.download);
  if (o.announce_fallback && !r.missing_official.empty()) std::cerr << FallbackNote(r, {}) << "\n";
  return LoadDetector(r.path);
}

DeDoDeDescriptor LoadDescriptorPreset(const std::string& name, const PresetOptions& o) {
  o.Check();
  const ResolvedModel r = ResolveModel(name, NetworkKind::kDescriptor, o.download);
  if (o.announce_fallback && !r.missing_official.empty()) std::cerr << FallbackNote({}, r) << "\n";
  const io::StateDict sd = io::LoadStateDict(r.path);
  DescriptorLoadOptions lo;
  lo.dinov2_dtype = o.dinov2_dtype;
  lo.dinov2_heads = o.dinov2_heads;
  bool combined = false;
  for (const auto& [k, t] : sd.entries) combined |= k.rfind("dinov2.", 0) == 0;
  if (GuessCheckpointKind(sd) == "descriptor_G" && !combined) lo.dinov2_path = Locate(o.dinov2, o.download);
  return LoadDescriptor(sd, lo);
}

LightGlue LoadLightGluePreset(const std::string& name, const std::string& descriptor, const PresetOptions& o,
                              LightGlueLoadReport* report) {
  o.Check();
  std::string n = name;
  if (n == "auto") {
    if (descriptor.empty())
      throw std::invalid_argument(
          "LightGlue weights 'auto' follow the descriptor, which is not known here; name "
          "them: --lightglue dedodeb (descriptor B), dedodeg (G) or a file");
    n = DefaultLightGlueFor(descriptor);
    if (n.empty())
      throw std::invalid_argument("no LightGlue weights are known for descriptor '" + descriptor +
                                  "' (dedodeb is for B, dedodeg for G); pass --lightglue FILE");
  }
  return LoadLightGlue(ResolveModel(n, NetworkKind::kLightGlue, o.download).path, report);
}

}  // namespace dedode::models
