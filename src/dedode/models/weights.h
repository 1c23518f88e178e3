// Locating weight files: an explicit path, else $DEDODE_WEIGHTS_DIR/<name>, else
// ~/.cache/dedode/<name>. Official file names map to their download URLs
// (see docs and shared/WEIGHTS.md) so a missing file gets an actionable message.
#pragma once

#include <string>
#include <vector>

namespace dedode::models {

struct OfficialWeights {
  const char* file;              // official file name
  const char* what;              // short description
  const char* url;               // download URL
  const char* sha256 = nullptr;  // pinned SHA-256 (hex) for --download; nullptr = none pinned yet
  const char* mirror = nullptr;  // a second place to get it from (named in messages), or nullptr
};

const std::vector<OfficialWeights>& OfficialWeightsList();

// The compact models trained by this project and shipped with it (docs/MODEL.md).
inline constexpr const char* kBundledDetector = "dedode_detector_S.pth";
inline constexpr const char* kBundledDescriptor = "dedode_descriptor_S.pth";
inline constexpr const char* kBundledLightGlue = "dedode_lightglue_S.pth";  // LightGlue for S (when shipped)
// S's upright descriptor (round 1, not steerable; alias S-upright): best on upright images
// with the round-2 detector (docs/MODEL.md, *Upright variant*).
inline constexpr const char* kBundledUprightDescriptor = "dedode_descriptor_S_upright.pth";

// Folders that hold the bundled models, in search order: $DEDODE_MODELS_DIR,
// <executable dir>/../share/dedode/models (an installed binary, also when relocated),
// the installed datadir relative to libdedode_core's folder (a program linking the
// installed library, also when the prefix was moved), the source tree's models/ (a build-tree binary), and the
// configured install prefix's share/dedode/models.
std::vector<std::string> BundledModelDirs();

// Resolves `name_or_path`. An existing path is returned as is; a bare file name is looked
// up in $DEDODE_WEIGHTS_DIR, ~/.cache/dedode, then BundledModelDirs(). Throws
// std::runtime_error listing the places searched and, for official names, the URL to
// download from.
std::string ResolveWeights(const std::string& name_or_path);

// Like ResolveWeights, but returns "" when nothing is found (still throws for a candidate
// that exists but is not a regular file).
std::string FindWeights(const std::string& name);

// A bundled model file by name, searched in BundledModelDirs() only (a user's file of the
// same name in $DEDODE_WEIGHTS_DIR cannot stand in for it); "" if absent.
std::string FindBundledModel(const std::string& name);

}  // namespace dedode::models
