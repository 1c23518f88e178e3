#include "dedode/models/load_preset.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <stdexcept>

#include "dedode/util/test_util.h"
#include "dedode/models/presets.h"
#include "dedode/models/weights.h"

namespace dedode::models {
namespace {

TEST(LoadPreset, AliasesNameTheOfficialFilesAndTheBundledModel) {
  EXPECT_EQ(ModelFileForAlias("L", NetworkKind::kDetector), "dedode_detector_L_v2.pth");
  EXPECT_EQ(ModelFileForAlias("L-v2", NetworkKind::kDetector), "dedode_detector_L_v2.pth");
  EXPECT_EQ(ModelFileForAlias("L-v1", NetworkKind::kDetector), "dedode_detector_L.pth");
  EXPECT_EQ(ModelFileForAlias("B", NetworkKind::kDescriptor), "dedode_descriptor_B.pth");
  EXPECT_EQ(ModelFileForAlias("G", NetworkKind::kDescriptor), "dedode_descriptor_G.pth");
  EXPECT_EQ(std::filesystem::path(ModelFileForAlias("S", NetworkKind::kDetector)).filename(), models::kBundledDetector);
  EXPECT_EQ(std::filesystem::path(ModelFileForAlias("S", NetworkKind::kDescriptor)).filename(),
            models::kBundledDescriptor);
  EXPECT_EQ(std::filesystem::path(ModelFileForAlias("S-upright", NetworkKind::kDescriptor)).filename(),
            models::kBundledUprightDescriptor);
  EXPECT_EQ(ModelFileForAlias("S-upright", NetworkKind::kDetector), ModelFileForAlias("S", NetworkKind::kDetector));
  // The upright descriptor is not steerable and has no LightGlue of its own.
  EXPECT_EQ(DefaultLightGlueFor("S-upright"), "");
  EXPECT_EQ(AutoMatcherFor("S-upright"), "dual-softmax");
  EXPECT_EQ(DefaultLightGlueFor("S"), "S");
  EXPECT_EQ(ModelFileForAlias("my/own.pth", NetworkKind::kDetector), "my/own.pth");
  test::ExpectError<std::invalid_argument>([] { ModelFileForAlias("B", NetworkKind::kDetector); }, {"descriptor"});
  test::ExpectError<std::invalid_argument>([] { ModelFileForAlias("L", NetworkKind::kDescriptor); }, {"detector"});
}

TEST(LoadPreset, MissingOfficialFileNamesItsUrlAndAutoFallsBackVisibly) {
  const std::string empty = test::TempDir();
  test::ScopedEnv w("DEDODE_WEIGHTS_DIR", empty), h("HOME", empty);
  test::ExpectError<std::runtime_error>(
      [] { ResolveModel("L", NetworkKind::kDetector); },
      {"dedode_detector_L_v2.pth", "https://github.com/Parskatt/DeDoDe/releases/download/v2/"});
  const ResolvedModel det = ResolveModel("auto", NetworkKind::kDetector);
  const ResolvedModel desc = ResolveModel("auto", NetworkKind::kDescriptor);
  EXPECT_EQ(det.missing_official, "dedode_detector_L_v2.pth");
  EXPECT_EQ(desc.missing_official, "dedode_descriptor_B.pth");
  const std::string note = FallbackNote(det, desc);
  EXPECT_NE(note.find("dedode_detector_L_v2.pth, dedode_descriptor_B.pth"), std::string::npos) << note;
  EXPECT_NE(note.find("detector and descriptor"), std::string::npos) << note;
  EXPECT_EQ(FallbackNote({}, {}), "");
  // The library loads them like the CLI: S through "auto".
  PresetOptions o;
  o.announce_fallback = false;
  EXPECT_EQ(LoadDetectorPreset("auto", o)->config().encoder_widths,
            LoadDetectorPreset("S", o)->config().encoder_widths);
  EXPECT_NE(LoadDetectorPreset("auto", o)->config().encoder_widths, DetectorLConfig().encoder_widths);
  // The DINOv2 storage is a Precision now: a bad name is refused where it is parsed.
  test::ExpectError<std::invalid_argument>([] { ParsePrecision("fp8", "--dinov2-dtype"); },
                                           {"--dinov2-dtype", "'fp8'"});
}

}  // namespace
}  // namespace dedode::models
