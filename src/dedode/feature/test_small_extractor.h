// Tests only: the bundled S at 64x64, cheap enough for the sanitizer suites.
#pragma once

#include <optional>

#include "dedode/feature/extractor.h"
#include "dedode/models/load_preset.h"

namespace dedode::test {

inline feature::Extractor SmallExtractor(int num_keypoints, bool with_descriptor = true) {
  models::PresetOptions p;
  p.announce_fallback = false;
  feature::ExtractorOptions o;
  o.size.width = o.size.height = 64;
  o.keypoints.num_keypoints = num_keypoints;
  std::optional<models::DeDoDeDescriptor> desc;
  if (with_descriptor) desc = models::LoadDescriptorPreset("S", p);
  return feature::Extractor(models::LoadDetectorPreset("S", p), desc, o);
}

}  // namespace dedode::test
