// Prior detections for DeDoDe detector training, as the official data_prep/prep_keypoints.py
// makes them from a MegaDepth scene's COLMAP model: for each image index, the 2-D points
// that have a 3-D point, as a float32 (n, 3) array of rows (x, y, point3D_id) in COLMAP
// pixel coordinates (first pixel centre at (0.5, 0.5)), saved with
// np.save(detections_<scene>.npy, {index: array}, allow_pickle=True). The index is the
// image's position in images.txt (the model's images sorted by IMAGE_ID), or, when the
// images are ordered by a list of names (a DKM scene info's image_paths), the position in
// that list, which is how the training loader indexes them.
// Alongside: detections3D_<scene>.npy, a plain float64 (max point3D_id + 1, 3) array of
// world xyz indexed by point3D_id, zeros for ids without a point.
// Like the official script, point ids are stored as float32, exact below 2^24.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "dedode/io/colmap_model.h"

namespace dedode::io {

// Largest point3D_id a dense detections3D array may be built for (1e8 rows = 2.4 GB).
constexpr int64_t kMaxDensePoint3DId = 100'000'000;
// Largest image index LoadDetectionsNpy accepts (exclusive).
constexpr int64_t kMaxDetectionsIndex = 10'000'000;

struct PriorDetections {
  std::vector<std::vector<cv::Vec3f>> detections;  // per index: (x, y, point3D_id) rows
  std::vector<int64_t> image_ids;                  // model IMAGE_ID of each index, -1 where it has none
  std::vector<std::string> names;                  // model image name of each index ("" where it has none)
  std::vector<cv::Vec3d> points3D;                 // row i: xyz of point3D_id i, zeros where the model has none
  int64_t max_point3D_id = -1;                     // largest id in points3D or referenced by a 2-D point
  int num_missing = 0;                             // requested names with no image of that basename in the model
  int64_t num_dangling = 0;                        // kept 2-D points whose point3D_id is not in points3D
};

// Detections of every image of `model`. With `order_by_image_names`, index k is the model
// image whose name has the same basename as entry k (directories are ignored on both
// sides); an entry with no such image gets an empty array and counts in num_missing, an
// empty entry (a None path in a scene info) gets an empty array and is not counted. Throws
// if a requested basename matches several model images, or if point ids exceed
// kMaxDensePoint3DId.
PriorDetections ComputePriorDetections(const ColmapModel& model,
                                       const std::vector<std::string>* order_by_image_names = nullptr);

// np.save(path, {k: detections[k] as float32 (n, 3) for every k}, allow_pickle=True): a
// .npy object array holding a pickled dict with int keys, which
// np.load(path, allow_pickle=True).item() returns.
void WriteDetectionsNpy(const PriorDetections& detections, const std::string& path);
// np.save(path, points3D as float64 (max_point3D_id + 1, 3)).
void WriteDetections3DNpy(const PriorDetections& detections, const std::string& path);

// Reads a detections_<scene>.npy (the official files or ours): a dict {int index: numeric
// (n, 3) array}, into a vector indexed by the key (indices without a key are empty). Also
// accepts (n, 2) arrays (third component set to -1, no 3-D point) and empty 1-D arrays.
// Throws naming the file and the key for anything else, or keys outside
// [0, kMaxDetectionsIndex).
std::vector<std::vector<cv::Vec3f>> LoadDetectionsNpy(const std::string& path);

// The "image_paths" entry of a DKM / DeDoDe prep_scene_info/<scene>.npy (numpy object
// array or list of str; None entries become ""), for order_by_image_names.
std::vector<std::string> ReadSceneInfoImagePaths(const std::string& path);

}  // namespace dedode::io
