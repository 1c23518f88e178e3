// On-disk cache of per-image features so interrupted benchmark runs resume. One .npz per
// (image, model files, extraction options); numpy reads it too:
// np.load(f) -> keypoints (K,2) float32 pixels, scores (K,), descriptions (K,D), size (2,) int64.
#pragma once

#include <optional>
#include <string>

#include "dedode/feature/extractor.h"

namespace dedode::eval {

class FeatureCache {
 public:
  // `dir` empty disables caching. `model_key` identifies the weights (e.g. paths + sizes).
  FeatureCache(std::string dir, std::string model_key, const feature::ExtractorOptions& options);
  std::optional<feature::ImageFeatures> Load(const std::string& image_path) const;
  void Store(const std::string& image_path, const feature::ImageFeatures& f) const;
  std::string PathFor(const std::string& image_path) const;
  bool enabled() const { return !dir_.empty(); }

 private:
  std::string dir_, key_;
};

// Stable 64-bit FNV-1a hash as 16 hex digits.
std::string HashHex(const std::string& text);
// "path:size:mtime" of a file, for cache keys.
std::string FileIdentity(const std::string& path);

}  // namespace dedode::eval
