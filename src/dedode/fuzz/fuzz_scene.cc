// libFuzzer target: pair lists and scene descriptions. The first byte picks the reader:
// 0 pairs_calibrated.txt, 1 LoFTR scene info (.npz pickle), 2 official detections_<scene>.npy,
// 3 DKM scene info image paths, 4 COLMAP text model, 5 COLMAP binary model. For the
// COLMAP models the rest is split into cameras / images / points3D by two 16-bit lengths.
#include <cstdint>
#include <filesystem>
#include <stdexcept>
#include <string>

#include "dedode/eval/pose_pairs.h"
#include "dedode/fuzz/fuzz_input.h"
#include "dedode/io/colmap_model.h"
#include "dedode/io/prior_detections.h"

namespace {

void Model(const uint8_t* d, size_t n, bool binary) {
  if (n < 4) return;
  const size_t a = std::min<size_t>(n - 4, size_t(d[0]) | size_t(d[1]) << 8);
  const size_t b = std::min<size_t>(n - 4 - a, size_t(d[2]) | size_t(d[3]) << 8);
  const uint8_t* p = d + 4;
  const std::string ext = binary ? ".bin" : ".txt";
  const std::string cams = dedode::fuzz::WriteInput(p, a, "cameras" + ext);
  dedode::fuzz::WriteInput(p + a, b, "images" + ext);
  dedode::fuzz::WriteInput(p + a + b, n - 4 - a - b, "points3D" + ext);
  const std::string dir = std::filesystem::path(cams).parent_path().string();
  const dedode::io::ColmapModel m =
      binary ? dedode::io::ReadColmapModelBinary(dir) : dedode::io::ReadColmapModelText(dir);
  (void)dedode::io::ComputePriorDetections(m).detections.size();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const uint8_t which = data[0] % 6;
  const uint8_t* d = data + 1;
  const size_t n = size - 1;
  try {
    switch (which) {
      case 0:
        (void)dedode::eval::ReadPairsCalibrated(dedode::fuzz::WriteInput(d, n, "pairs.txt")).size();
        break;
      case 1:
        (void)dedode::eval::ReadLoftrSceneInfo(dedode::fuzz::WriteInput(d, n, "scene.npz")).size();
        break;
      case 2:
        (void)dedode::io::LoadDetectionsNpy(dedode::fuzz::WriteInput(d, n, "detections.npy")).size();
        break;
      case 3:
        (void)dedode::io::ReadSceneInfoImagePaths(dedode::fuzz::WriteInput(d, n, "info.npy")).size();
        break;
      case 4:
        Model(d, n, false);
        break;
      case 5:
        Model(d, n, true);
        break;
    }
  } catch (const std::exception&) {}
  return 0;
}
