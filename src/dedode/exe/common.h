// Shared pieces of the `dedode` subcommands: flag binding to the library option structs
// and output writers.
#pragma once

#include <CLI/CLI.hpp>

#include <string>

#include "dedode/feature/extractor.h"
#include "dedode/feature/matcher.h"

namespace dedode::exe {

// Flags common to detect and match, bound to library options.
struct CommonFlags {
  std::string detector = "auto";                       // --detector (auto: official L v2, else bundled S)
  std::string descriptor = "auto";                     // --descriptor (auto: official B, else bundled S)
  std::string size = "784x784";                        // --size WxH
  int threads = 0;                                     // --threads (0 = all cores)
  std::string dinov2 = "dinov2_vitl14_pretrain.pth";   // --dinov2 (descriptor G only)
  std::string dinov2_dtype = "fp32";                   // --dinov2-dtype
  int dinov2_heads = 0;                                // --dinov2-heads (0 = official variant)
  feature::ExtractorOptions extractor;                 // keypoints, device, aspect
};

void AddCommonFlags(CLI::App& app, CommonFlags& flags, bool descriptor_default);
void AddMatcherFlags(CLI::App& app, feature::MatcherOptions& options);

// Model files from the flags: aliases L / L-v2 / L-v1 / B / G map to the official file
// names, S to the bundled compact model's path (docs/MODEL.md; util::FindBundledModel),
// then util::ResolveWeights finds them. Descriptor G also loads --dinov2.
models::DeDoDeDetector LoadDetectorFromFlags(const CommonFlags& flags);
models::DeDoDeDescriptor LoadDescriptorFromFlags(const CommonFlags& flags);
std::string ModelFile(const std::string& name_or_alias, bool detector);

// Resolves "auto": the official file (L v2 / B) when util::FindWeights finds it, else the
// bundled S (its path). Other values are returned unchanged. *missing gets the official
// file name when the bundled model stands in for it ("" otherwise).
std::string ResolveAutoModel(const std::string& flag, bool detector, std::string* missing);

// Replaces "auto" in --detector / --descriptor by the file that will run and prints one
// line to stderr when a bundled model stands in for missing official weights.
void ResolveModelFlags(CommonFlags& flags);

// Applies --threads and --size, resolves "auto" models (ResolveModelFlags), validates,
// returns the extractor options.
feature::ExtractorOptions Finalize(CommonFlags& flags);

// "784x784" -> (784, 784); throws std::invalid_argument with the offending text.
void ParseSize(const std::string& text, int* width, int* height);

// Lower-cased extension of a path including the dot ("" if none).
std::string Extension(const std::string& path);

// Writes text to a file, throwing naming the file on failure.
void WriteText(const std::string& path, const std::string& text);

}  // namespace dedode::exe
