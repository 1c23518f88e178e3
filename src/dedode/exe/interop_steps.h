// The steps `dedode extract`, `match-pairs` and `sfm` share: each loads what the flags
// name, runs the library step with a progress line and prints its summary.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "dedode/exe/common.h"
#include "dedode/feature/extractor.h"
#include "dedode/feature/feature_matcher.h"
#include "dedode/interop/extract_folder.h"
#include "dedode/interop/match_pairs.h"

namespace dedode::exe {

// `ready` (if set) sees the built extractor before the first image: sfm checks there that
// the matcher and the steerer fit its descriptions.
interop::FolderExtractionReport RunFolderExtraction(
    CommonFlags& common, interop::FolderExtractionOptions folder,
    const std::function<void(const feature::Extractor&)>& ready = nullptr);
// Throws std::invalid_argument, before any work, when `matcher` (LightGlue's input_dim) or
// the steerer `steerer_spec` ("" = none) does not take `dim`-dimensional descriptions.
void CheckMatchingFits(const feature::FeatureMatcher& matcher, const std::string& steerer_spec, int64_t dim,
                       const std::string& descriptor, const char* command);

// Pair generator flags: --pairs exhaustive | sequential | FILE, --window K.
struct PairFlags {
  std::string pairs = "exhaustive";  // exhaustive | sequential | a pairs file
  int window = 10;                   // sequential: each image with the next K
  std::string pairs_out;             // write the generated pairs here (hloc pairs.txt)
};
void AddPairFlags(CLI::App& app, PairFlags& flags);
// The pairs the flags name, over the images of `features_path` (sorted names).
std::vector<interop::ImagePair> MakePairs(const PairFlags& flags, const std::string& features_path);

// Prints the matcher's summary, a progress line and the report.
interop::PairMatchingReport RunPairMatching(const std::string& features, const std::vector<interop::ImagePair>& pairs,
                                            const std::string& output, const feature::FeatureMatcher& matcher,
                                            const interop::PairMatchingOptions& options);

}  // namespace dedode::exe
