#include "dedode/exe/common.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <stdexcept>
#include <thread>

#include "dedode/models/presets.h"
#include "dedode/util/weights.h"

namespace dedode::exe {

void AddCommonFlags(CLI::App& app, CommonFlags& f, bool descriptor_default) {
  app.add_option("--detector", f.detector,
                 "Detector weights: a path, a file name looked up in $DEDODE_WEIGHTS_DIR, ~/.cache/dedode and "
                 "the bundled models, L (official v2) / L-v1, S (bundled compact model), or auto (L if its "
                 "file is found, else S)")
      ->capture_default_str();
  if (!descriptor_default) f.descriptor.clear();
  app.add_option("--descriptor", f.descriptor,
                 descriptor_default
                     ? "Descriptor weights: path, file name, B / G (official), S (bundled), or auto (B if found, else S)"
                     : "Descriptor weights (optional: also describe the keypoints; path, file name, B / G / S / auto)")
      ->capture_default_str();
  app.add_option("-n,--num-keypoints", f.extractor.keypoints.num_keypoints, "Keypoints per image (top-k)")
      ->capture_default_str();
  app.add_option("--size", f.size, "Inference size WxH (the official default is 784x784)")->capture_default_str();
  app.add_flag("--keep-aspect", f.extractor.size.keep_aspect,
               "Keep the aspect ratio: longest side = max(W, H), the other rounded to a multiple of 8");
  app.add_flag("!--no-coverage", f.extractor.keypoints.increase_coverage,
               "Disable the coverage reweighting of the score map (on by default, as official)");
  app.add_flag("--nms", f.extractor.keypoints.use_nms, "Keep only 3x3 local maxima before top-k");
  app.add_flag("--remove-borders", f.extractor.keypoints.remove_borders, "Ignore the 4-pixel image border");
  app.add_option("--threads", f.threads, "CPU threads (0 = all cores)")->capture_default_str();
  app.add_option("--device", f.extractor.device, "Device: cpu or cuda[:N]")->capture_default_str();
  app.add_option("--precision", f.extractor.precision,
                 "Network precision: fp32, bf16 (CPU with oneDNN or CUDA), fp16 (CUDA)")
      ->capture_default_str();
  app.add_option("--encoder-conv", f.extractor.encoder_conv,
                 "VGG 3x3 convolutions: auto (fp32: direct; bf16 on AVX-512 CPUs: fp32 Winograd), direct, "
                 "winograd (CPU, oneDNN fp32 Winograd F(4x4,3x3))")
      ->capture_default_str();
  app.add_option("--dinov2", f.dinov2, "DINOv2 weights for descriptor G (path or file name)")->capture_default_str();
  app.add_option("--dinov2-dtype", f.dinov2_dtype, "Storage of the frozen DINOv2: fp32, bf16, fp16 (CUDA)")
      ->capture_default_str();
  app.add_option("--dinov2-heads", f.dinov2_heads,
                 "DINOv2 attention heads (0 = from embed_dim for the official S/B/L/g variants)")
      ->capture_default_str();
  app.add_flag("--reference-engine", f.extractor.reference_engine,
               "Run the plain module graph (unfused, fp32) instead of the fused inference engine");
}

void AddMatcherFlags(CLI::App& app, feature::MatcherOptions& o) {
  app.add_option("--inv-temp", o.inv_temperature, "Dual-softmax inverse temperature")->capture_default_str();
  app.add_option("--threshold", o.threshold, "Minimum match probability, in [0, 1)")->capture_default_str();
  app.add_flag("!--no-normalize", o.normalize, "Do not L2-normalise descriptions before matching");
}

// The bundled S by its folders only; an error naming them when it is absent.
std::string BundledModel(bool detector) {
  const std::string name = detector ? util::kBundledDetector : util::kBundledDescriptor;
  const std::string path = util::FindBundledModel(name);
  if (path.empty()) {
    std::string msg = "the bundled model " + name + " was not found; searched:";
    for (const auto& d : util::BundledModelDirs()) msg += "\n  " + d + "/" + name;
    throw std::runtime_error(msg + "\n(set $DEDODE_MODELS_DIR to the repository's models/ folder)");
  }
  return path;
}

std::string ModelFile(const std::string& n, bool detector) {
  if (n == "S") return BundledModel(detector);
  if (detector) {
    if (n == "L" || n == "L-v2") return "dedode_detector_L_v2.pth";
    if (n == "L-v1") return "dedode_detector_L.pth";
    if (n == "B" || n == "G") throw std::invalid_argument("--detector " + n + ": " + n + " is a descriptor (use --descriptor)");
  } else {
    if (n == "B") return "dedode_descriptor_B.pth";
    if (n == "G") return "dedode_descriptor_G.pth";
    if (n == "L" || n == "L-v2" || n == "L-v1")
      throw std::invalid_argument("--descriptor " + n + ": " + n + " is a detector (use --detector)");
  }
  return n;
}

std::string ResolveAutoModel(const std::string& flag, bool detector, std::string* missing) {
  missing->clear();
  if (flag != "auto") return flag;
  const std::string official = ModelFile(detector ? "L" : "B", detector);
  if (!util::FindWeights(official).empty()) return official;
  *missing = official;
  return BundledModel(detector);
}

void ResolveModelFlags(CommonFlags& f) {
  std::string det_missing, desc_missing;
  f.detector = ResolveAutoModel(f.detector, true, &det_missing);
  if (!f.descriptor.empty()) f.descriptor = ResolveAutoModel(f.descriptor, false, &desc_missing);
  if (det_missing.empty() && desc_missing.empty()) return;
  const bool both = !det_missing.empty() && !desc_missing.empty();
  const std::string missing = both ? det_missing + ", " + desc_missing : det_missing + desc_missing;
  const std::string dir = std::filesystem::path(det_missing.empty() ? f.descriptor : f.detector).parent_path().string();
  std::cerr << "dedode: official weights not found (" << missing << "); running the bundled compact model S as "
            << (both ? "detector and descriptor" : det_missing.empty() ? "descriptor" : "detector") << " (" << dir
            << ", docs/MODEL.md). Official weights: https://github.com/Parskatt/DeDoDe/releases into "
            << "$DEDODE_WEIGHTS_DIR or ~/.cache/dedode\n";
}

models::DeDoDeDetector LoadDetectorFromFlags(const CommonFlags& f) {
  return models::LoadDetector(util::ResolveWeights(ModelFile(f.detector, true)));
}

models::DeDoDeDescriptor LoadDescriptorFromFlags(const CommonFlags& f) {
  const std::string path = util::ResolveWeights(ModelFile(f.descriptor, false));
  const io::StateDict sd = io::LoadStateDict(path);
  models::DescriptorLoadOptions o;
  o.dinov2_dtype = f.dinov2_dtype;
  o.dinov2_heads = f.dinov2_heads;
  bool combined = false;
  for (const auto& [k, t] : sd.entries) combined |= k.rfind("dinov2.", 0) == 0;
  if (models::GuessCheckpointKind(sd) == "descriptor_G" && !combined) o.dinov2_path = util::ResolveWeights(f.dinov2);
  return models::LoadDescriptor(sd, o);
}

void ParseSize(const std::string& text, int* w, int* h) {
  const auto x = text.find_first_of("xX");
  auto num = [&](const std::string& s) {
    if (s.empty() || s.size() > 6 || s.find_first_not_of("0123456789") != std::string::npos)
      throw std::invalid_argument("--size must look like WxH (e.g. 784x784), got '" + text + "'");
    return std::stoi(s);
  };
  if (x == std::string::npos) throw std::invalid_argument("--size must look like WxH (e.g. 784x784), got '" + text + "'");
  *w = num(text.substr(0, x));
  *h = num(text.substr(x + 1));
  if (*w < 8 || *h < 8) throw std::invalid_argument("--size sides must be at least 8, got '" + text + "'");
}

feature::ExtractorOptions Finalize(CommonFlags& f) {
  if (f.threads < 0) throw std::invalid_argument("--threads must be >= 0");
  const int n = f.threads > 0 ? f.threads : int(std::max(1u, std::thread::hardware_concurrency()));
  at::set_num_threads(n);
  ParseSize(f.size, &f.extractor.size.width, &f.extractor.size.height);
  f.extractor.keypoints.Check();
  ResolveModelFlags(f);
  return f.extractor;
}

std::string Extension(const std::string& path) {
  const auto slash = path.find_last_of('/');
  const auto dot = path.find_last_of('.');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return "";
  std::string e = path.substr(dot);
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return e;
}

void WriteText(const std::string& path, const std::string& text) {
  std::ofstream out(path);
  if (!out) throw std::runtime_error(path + ": cannot open for writing");
  out << text;
  if (!out) throw std::runtime_error(path + ": write failed");
}

}  // namespace dedode::exe
