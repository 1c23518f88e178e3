#include "dedode/exe/common.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "dedode/util/device.h"
#include "dedode/util/launcher_env.h"
#include "dedode/util/atomic_file.h"

namespace dedode::exe {

void AddCommonFlags(CLI::App& app, CommonFlags& f, bool descriptor_default) {
  app.add_option("--detector", f.detector,
                 "Detector weights: a path, a file name looked up in $DEDODE_WEIGHTS_DIR, ~/.cache/dedode and "
                 "the bundled models, L (official v2) / L-v1, S (bundled compact model), or auto (L if its "
                 "file is found, else S)")
      ->capture_default_str();
  if (!descriptor_default) f.descriptor.clear();
  app.add_option(
         "--descriptor", f.descriptor,
         descriptor_default
             ? "Descriptor weights: path, file name, B / G (official), S (bundled, SO2-steerable), S-upright "
               "(bundled, upright images only), or auto (B if found, else S)"
             : "Descriptor weights (optional: also describe the keypoints; path, file name, B / G / S / S-upright / "
               "auto)")
      ->capture_default_str();
  app.add_option("-n,--num-keypoints", f.extractor.keypoints.num_keypoints, "Keypoints per image (top-k)")
      ->capture_default_str();
  app.add_option("--size", f.size, "Inference size WxH (the official default is 784x784)")->capture_default_str();
  app.add_option("--scales", f.scales,
                 "Image pyramid: comma list of inference sizes relative to --size, e.g. 1,0.71,0.5 for matching "
                 "across scale changes of ~2-3x (-n keypoints at each level; ~1.75x the pixels; matching picks one "
                 "level of each image); 1 = single scale, as official")
      ->capture_default_str();
  app.add_flag("--keep-aspect", f.extractor.size.keep_aspect,
               "Keep the aspect ratio: longest side = max(W, H), the other rounded to a multiple of 8");
  app.add_flag("!--no-coverage", f.extractor.keypoints.increase_coverage,
               "Disable the coverage reweighting of the score map (on by default, as official)");
  app.add_flag("--nms", f.extractor.keypoints.use_nms, "Keep only 3x3 local maxima before top-k");
  app.add_flag("--remove-borders", f.extractor.keypoints.remove_borders, "Ignore the 4-pixel image border");
  app.add_option("--threads", f.threads, "CPU threads (0 = all cores)")->capture_default_str();
  app.add_option("--device", f.device, "Device: cpu or cuda[:N]")->capture_default_str();
  app.add_option("--precision", f.precision, "Network precision: fp32, bf16 (CPU with oneDNN or CUDA), fp16 (CUDA)")
      ->capture_default_str();
  app.add_option(
         "--encoder-conv", f.encoder_conv,
         "VGG 3x3 convolutions: auto (CPUs where oneDNN has it, any precision: fp32 Winograd; else direct), direct, "
         "winograd (CPU, oneDNN fp32 Winograd F(4x4,3x3))")
      ->capture_default_str();
  app.add_option("--dinov2", f.dinov2, "DINOv2 weights for descriptor G (path or file name)")->capture_default_str();
  app.add_option("--dinov2-dtype", f.dinov2_dtype, "Storage of the frozen DINOv2: fp32, bf16, fp16 (CUDA)")
      ->capture_default_str();
  app.add_option("--dinov2-heads", f.dinov2_heads,
                 "DINOv2 attention heads (0 = from embed_dim for the official S/B/L/g variants)")
      ->capture_default_str();
  app.add_flag("--download", f.download,
               "Download missing official weights (L, L-v1, B, G, DINOv2; also auto) over HTTPS into "
               "$DEDODE_WEIGHTS_DIR or ~/.cache/dedode; size checked, SHA-256 printed (and checked where pinned), "
               "validated by the restricted loader (no network use without it)");
  app.add_flag("--reference-engine", f.extractor.reference_engine,
               "Run the plain module graph (unfused, fp32) instead of the fused inference engine");
}

void AddMatcherFlags(CLI::App& app, feature::MatcherOptions& o) {
  app.add_option("--inv-temp", o.inv_temperature, "Dual-softmax inverse temperature")->capture_default_str();
  app.add_option("--threshold", o.threshold, "Minimum match probability, in [0, 1)")->capture_default_str();
  app.add_flag("!--no-normalize", o.normalize, "Do not L2-normalise descriptions before matching");
}

void AddSteerFlags(CLI::App& app, SteerFlags& f, const std::string& steerer_help) {
  app.add_option("--steerer", f.steerer, steerer_help)->capture_default_str();
  app.add_option("--steer-mode", f.mode, "max-sim | max-matches | subset (rotation_steerers' matchers; dual-softmax only)")
      ->capture_default_str();
  app.add_option("--steer-subset", f.steering.subset_size,
                 "Keypoints per image for the turn estimate: subset mode (0 = 1000) and LightGlue (0 = 4000)")
      ->capture_default_str();
}

std::string ResolveSteerFlags(SteerFlags& f, const std::string& descriptor, const char* command) {
  f.steering.mode = feature::ParseSteerMode(f.mode);
  f.steering.Check();
  if (f.steerer == "none") return "";
  if (f.steerer.empty() || f.steerer == "auto") {
    if (descriptor.empty())
      throw std::invalid_argument(std::string(command) +
                                  ": --steerer auto needs the descriptor, which is not known here (features.h5 does "
                                  "not record it): name the steerer (SO2 for the bundled S, C4 for B-C4 / G-C4) or none");
    return feature::DefaultSteererSpec(descriptor);
  }
  feature::CheckSteererSpec(f.steerer);  // before any work; the dimension is checked at the first match
  return f.steerer;
}

void AddMatchingFlags(CLI::App& app, MatchingFlags& f) {
  app.add_option("--matcher", f.matcher,
                 "dual-softmax (DeDoDe's), lightglue (--lightglue weights) or auto (LightGlue where weights for the "
                 "descriptor are found: the bundled S's own, kornia's dedodeb / dedodeg for B / G; else dual-softmax)")
      ->capture_default_str();
  app.add_option("--lightglue", f.lightglue,
                 "LightGlue weights: a path, a file name looked up like the networks, dedodeb / dedodeg (kornia's, "
                 "for descriptor B / G), or auto (the one for --descriptor)")
      ->capture_default_str();
  app.add_option("--threshold", f.threshold,
                 "Match threshold in [0, 1): dual-softmax minimum probability (default 0.01), LightGlue "
                 "filter_threshold (default 0.1); -1 = the matcher's default")
      ->capture_default_str();
  feature::MatcherOptions& d = f.options.dual_softmax;
  app.add_option("--inv-temp", d.inv_temperature, "Dual-softmax inverse temperature")->capture_default_str();
  app.add_flag("!--no-normalize", d.normalize, "Dual-softmax: do not L2-normalise descriptions before matching");
  feature::LevelSelectionOptions& v = f.options.levels;
  app.add_option("--level-subset", v.subset_size,
                 "Multi-scale features (--scales): keypoints per level for the estimate of the level pair to match")
      ->capture_default_str();
  app.add_option("--level-verify-px", v.verify_px,
                 "Multi-scale features: rank level pairs by fundamental-RANSAC inliers at this many pixels (0 = by "
                 "mutual matches)")
      ->capture_default_str();
  app.add_option("--level-verify-iterations", v.verify_iterations,
                 "Multi-scale features: RANSAC iteration cap of that check, per level pair")
      ->capture_default_str();
  feature::LightGlueOptions& l = f.options.lightglue;
  app.add_option("--depth-confidence", l.depth_confidence,
                 "LightGlue adaptive depth: stop once this fraction of points is confident (-1 = off)")
      ->capture_default_str();
  app.add_option("--lightglue-precision", f.lightglue_precision,
                 "LightGlue's linear layers: fp32 (as the official) or bf16 (~1.2x faster on our AVX-512 CPU; 99.8% of "
                 "the matches unchanged)")
      ->capture_default_str();
  app.add_option("--width-confidence", l.width_confidence,
                 "LightGlue point pruning: drop confident points of matchability < 1 - this (-1 = off)")
      ->capture_default_str();
}

std::shared_ptr<const feature::FeatureMatcher> MakeMatcherFromFlags(MatchingFlags& f, const std::string& descriptor,
                                                                    c10::Device device, bool download) {
  feature::FeatureMatcherOptions& o = f.options;
  // auto: named LightGlue weights mean LightGlue; else the descriptor decides (without a
  // known descriptor, as in match-pairs and bench-match: dual-softmax).
  if (f.matcher == "auto" && f.lightglue != "auto") f.matcher = "lightglue";
  if (f.matcher == "auto") f.matcher = descriptor.empty() ? "dual-softmax" : models::AutoMatcherFor(descriptor);
  o.type = feature::ParseMatcherType(f.matcher);
  o.device = device;
  o.lightglue.precision = models::ParsePrecision(f.lightglue_precision, "--lightglue-precision");
  if (f.threshold != -1) {
    if (!(f.threshold >= 0 && f.threshold < 1))
      throw std::invalid_argument("--threshold must be in [0, 1) or -1 (the matcher's default), got " +
                                  std::to_string(f.threshold));
    (o.type == feature::MatcherType::kLightGlue ? o.lightglue.filter_threshold : o.dual_softmax.threshold) =
        f.threshold;
  }
  o.Check();
  if (o.type == feature::MatcherType::kDualSoftmax) return std::make_shared<const feature::FeatureMatcher>(o);
  models::PresetOptions po;
  po.download = download;
  return std::make_shared<const feature::FeatureMatcher>(o, models::LoadLightGluePreset(f.lightglue, descriptor, po));
}

void ResolveModelFlags(CommonFlags& f) {
  const models::ResolvedModel det = models::ResolveModel(f.detector, models::NetworkKind::kDetector, f.download);
  models::ResolvedModel desc;
  if (!f.descriptor.empty()) desc = models::ResolveModel(f.descriptor, models::NetworkKind::kDescriptor, f.download);
  f.detector = det.path;
  if (!f.descriptor.empty()) f.descriptor = desc.path;
  const std::string note = models::FallbackNote(det, desc);
  if (!note.empty()) std::cerr << note << "\n";
}

models::PresetOptions PresetOptionsFromFlags(const CommonFlags& f) {
  models::PresetOptions o;
  o.dinov2 = f.dinov2;
  o.dinov2_dtype = models::ParsePrecision(f.dinov2_dtype, "--dinov2-dtype");
  o.dinov2_heads = f.dinov2_heads;
  o.download = f.download;
  o.announce_fallback = false;  // ResolveModelFlags printed the one line
  return o;
}

models::DeDoDeDetector LoadDetectorFromFlags(const CommonFlags& f) {
  return models::LoadDetectorPreset(f.detector, PresetOptionsFromFlags(f));
}

models::DeDoDeDescriptor LoadDescriptorFromFlags(const CommonFlags& f) {
  return models::LoadDescriptorPreset(f.descriptor, PresetOptionsFromFlags(f));
}

void ParseSize(const std::string& text, int* w, int* h) {
  const auto x = text.find_first_of("xX");
  auto num = [&](const std::string& s) {
    if (s.empty() || s.size() > 6 || s.find_first_not_of("0123456789") != std::string::npos)
      throw std::invalid_argument("--size must look like WxH (e.g. 784x784), got '" + text + "'");
    return std::stoi(s);
  };
  if (x == std::string::npos)
    throw std::invalid_argument("--size must look like WxH (e.g. 784x784), got '" + text + "'");
  *w = num(text.substr(0, x));
  *h = num(text.substr(x + 1));
  if (*w < 8 || *h < 8) throw std::invalid_argument("--size sides must be at least 8, got '" + text + "'");
}

std::vector<double> ParseScales(const std::string& text) {
  std::vector<double> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    size_t used = 0;
    double v = 0;
    try {
      v = std::stod(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (item.empty() || used != item.size())
      throw std::invalid_argument("--scales must be a comma list of numbers (e.g. 1,0.71,0.5), got '" + text + "'");
    out.push_back(v);
  }
  if (out.empty() || (!text.empty() && text.back() == ','))
    throw std::invalid_argument("--scales must be a comma list of numbers (e.g. 1,0.71,0.5), got '" + text + "'");
  return out;
}

void ParseShard(const std::string& text, int* k, int* n, const char* command) {
  if (text == "auto") {
    const util::LauncherShard s = util::ReadLauncherShard(util::ProcessEnv());
    *k = s.index;
    *n = s.count;
    std::cerr << command << ": shard " << s.index << "/" << s.count << " from the " << s.launcher
              << " environment\n";
    return;
  }
  const size_t slash = text.find('/');
  try {
    size_t used = 0;
    if (slash == std::string::npos) throw std::invalid_argument("");
    *k = std::stoi(text.substr(0, slash), &used);
    if (used != slash) throw std::invalid_argument("");
    *n = std::stoi(text.substr(slash + 1), &used);
    if (used != text.size() - slash - 1) throw std::invalid_argument("");
  } catch (const std::exception&) {
    throw std::invalid_argument("--shard must be k/n (e.g. 2/4) or auto, got '" + text + "'");
  }
  if (*n < 1 || *k < 1 || *k > *n)
    throw std::invalid_argument("--shard k/n needs 1 <= k <= n, got '" + text + "'");
}

feature::ExtractorOptions Finalize(CommonFlags& f) {
  if (f.threads < 0) throw std::invalid_argument("--threads must be >= 0");
  const int n = f.threads > 0 ? f.threads : int(std::max(1u, std::thread::hardware_concurrency()));
  at::set_num_threads(n);
  ParseSize(f.size, &f.extractor.size.width, &f.extractor.size.height);
  f.extractor.scales = ParseScales(f.scales);
  f.extractor.device = util::ParseDevice(f.device);
  f.extractor.precision = models::ParsePrecision(f.precision);
  f.extractor.encoder_conv = models::ParseEncoderConv(f.encoder_conv);
  f.extractor.Check();
  PresetOptionsFromFlags(f).Check();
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

void WriteText(const std::string& path, const std::string& text) { util::WriteFileAtomically(path, text); }

}  // namespace dedode::exe
