// Calibrated image pairs for relative-pose benchmarks, from LoFTR's MegaDepth-1500 scene
// infos (pickled dicts despite the .npz name: image_paths, depth_paths, intrinsics,
// poses as numpy object arrays; pair_infos as ((i, j), overlap, central_matches)) or from
// glue-factory's pairs_calibrated.txt (one pair per line: name0 name1 K0[9] K1[9] R[9] t[3]).
#pragma once

#include <opencv2/core.hpp>

#include <string>
#include <vector>

namespace dedode::eval {

struct PosePair {
  std::string image0, image1;  // paths relative to the data root
  cv::Matx33d K0, K1;          // intrinsics of the original images
  cv::Matx33d R;               // relative rotation 0 -> 1
  cv::Vec3d t;                 // relative translation 0 -> 1 (x1 = R x0 + t)
  double overlap = -1;         // covisibility score if known
  std::string scene;           // scene-info file it came from
};

// One LoFTR scene-info file: its pairs with relative poses (official
// compute_relative_pose from the world-to-camera poses).
std::vector<PosePair> ReadLoftrSceneInfo(const std::string& path);

// The five MegaDepth-1500 scene files (official scene_names) under `dir`.
std::vector<std::string> MegaDepth1500SceneFiles(const std::string& dir);

// glue-factory / LightGlue pairs_calibrated.txt.
std::vector<PosePair> ReadPairsCalibrated(const std::string& path);
// Writes the same format (used by the synthetic scene generator).
void WritePairsCalibrated(const std::vector<PosePair>& pairs, const std::string& path);

}  // namespace dedode::eval
