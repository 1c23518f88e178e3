// Shared pieces of the `dedode` subcommands: flag binding to the library option structs
// and output writers.
#pragma once

#include <CLI/CLI.hpp>

#include <memory>
#include <string>

#include "dedode/feature/extractor.h"
#include "dedode/feature/feature_matcher.h"
#include "dedode/feature/matcher.h"
#include "dedode/feature/steered_feature_matcher.h"
#include "dedode/models/load_preset.h"

namespace dedode::exe {

// Flags common to detect and match, bound to library options.
struct CommonFlags {
  std::string detector = "auto";                      // --detector (auto: official L v2, else bundled S)
  std::string descriptor = "auto";                    // --descriptor (auto: official B, else bundled S)
  std::string size = "784x784";                       // --size WxH
  std::string scales = "1";                           // --scales: comma list, parsed into extractor.scales
  int threads = 0;                                    // --threads (0 = all cores)
  std::string dinov2 = "dinov2_vitl14_pretrain.pth";  // --dinov2 (descriptor G only)
  std::string dinov2_dtype = "fp32";                  // --dinov2-dtype
  int dinov2_heads = 0;                               // --dinov2-heads (0 = official variant)
  std::string device = "cpu";                         // --device, parsed into extractor.device
  std::string precision = "fp32";                     // --precision, parsed into extractor.precision
  std::string encoder_conv = "auto";                  // --encoder-conv, parsed into extractor.encoder_conv
  bool download = false;                              // --download missing official weights
  feature::ExtractorOptions extractor;                // keypoints, aspect (device etc. set by Finalize)
};

void AddCommonFlags(CLI::App& app, CommonFlags& flags, bool descriptor_default);
// The dual-softmax matcher's flags alone (--inv-temp, --threshold, --no-normalize).
void AddMatcherFlags(CLI::App& app, feature::MatcherOptions& options);

// The matcher flags of match, match-pairs, sfm and eval, bound to FeatureMatcherOptions.
struct MatchingFlags {
  std::string matcher = "auto";            // --matcher dual-softmax | lightglue | auto (resolved by MakeMatcherFromFlags)
  std::string lightglue = "auto";          // --lightglue FILE | dedodeb | dedodeg | auto (the descriptor's)
  double threshold = -1;                   // --threshold (-1: 0.01 dual-softmax, 0.1 LightGlue)
  std::string lightglue_precision = "fp32";  // --lightglue-precision fp32 | bf16
  feature::FeatureMatcherOptions options;  // --inv-temp, --no-normalize, --depth-confidence, --width-confidence
};
void AddMatchingFlags(CLI::App& app, MatchingFlags& flags);

// --steerer, --steer-mode, --steer-subset (feature/steered_feature_matcher.h).
struct SteerFlags {
  std::string steerer;                // --steerer: C4 | SO2[:order] | FILE[:order] | none | auto (the descriptor's)
  std::string mode = "max-sim";       // --steer-mode
  feature::SteeringOptions steering;  // subset_size from --steer-subset
};
// SteerFlags whose --steerer defaults to none (match-pairs, sfm: steering costs per pair).
inline SteerFlags NoSteererByDefault() {
  SteerFlags f;
  f.steerer = "none";
  return f;
}
// `steerer_help` describes the command's default, which `flags.steerer` holds.
void AddSteerFlags(CLI::App& app, SteerFlags& flags, const std::string& steerer_help);
// Parses --steer-mode, checks the flags and returns the steerer spec to run ("" = none):
// "auto" (or "" where the command's default is auto) becomes the steerer `descriptor` was
// trained with (feature::DefaultSteererSpec; "" for one without); `descriptor` == "" means
// the command does not know it, and auto is refused there.
std::string ResolveSteerFlags(SteerFlags& flags, const std::string& descriptor, const char* command);
// Parses and checks the flags and builds the matcher on `device`; LightGlue "auto" takes
// the one trained for `descriptor` (the resolved --descriptor). Prints nothing.
std::shared_ptr<const feature::FeatureMatcher> MakeMatcherFromFlags(MatchingFlags& flags, const std::string& descriptor,
                                                                    c10::Device device, bool download);

// The networks named by the flags (models/load_preset.h: paths, file names, aliases, S,
// auto; descriptor G pairs --dinov2).
models::DeDoDeDetector LoadDetectorFromFlags(const CommonFlags& flags);
models::DeDoDeDescriptor LoadDescriptorFromFlags(const CommonFlags& flags);
models::PresetOptions PresetOptionsFromFlags(const CommonFlags& flags);

// Replaces "auto" and aliases in --detector / --descriptor by the file that will run and
// prints one line to stderr when a bundled model stands in for missing official weights.
void ResolveModelFlags(CommonFlags& flags);

// Applies --threads, --size, --device, --precision and --encoder-conv, resolves the models
// (ResolveModelFlags), validates (ExtractorOptions::Check), returns the extractor options.
feature::ExtractorOptions Finalize(CommonFlags& flags);

// --shard: "k/n" (1 <= k <= n), or "auto": this array job task's shard (Slurm arrays,
// Kubernetes Indexed Jobs; util/launcher_env.h), announced on stderr by `command`.
void ParseShard(const std::string& text, int* k, int* n, const char* command);

// "784x784" -> (784, 784); throws std::invalid_argument with the offending text.
void ParseSize(const std::string& text, int* width, int* height);
// "1,0.71,0.5" -> {1, 0.71, 0.5}; throws std::invalid_argument naming --scales.
std::vector<double> ParseScales(const std::string& text);

// Lower-cased extension of a path including the dot ("" if none).
std::string Extension(const std::string& path);

// Writes text to a file, throwing naming the file on failure.
void WriteText(const std::string& path, const std::string& text);

}  // namespace dedode::exe
