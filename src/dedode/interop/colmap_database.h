// A COLMAP 3.8 database (SQLite, libsqlite3) as COLMAP's feature/database.h defines it:
// tables cameras, images, keypoints, descriptors, matches, two_view_geometries with
// COLMAP's column names and blob layouts (row-major, float32 keypoints, uint32 matches).
// Pair ids follow COLMAP's rule: for image ids a < b, pair_id = a * 2147483647 + b; a
// pair given as (b, a) is stored as (a, b) with the two match columns swapped.
#pragma once

#include <ATen/core/Tensor.h>

#include <cstdint>
#include <string>
#include <vector>

struct sqlite3;

namespace dedode::interop {

class ColmapDatabase {
 public:
  // Creates `path` with COLMAP's schema; refuses an existing file unless `overwrite`.
  ColmapDatabase(const std::string& path, bool overwrite);
  ~ColmapDatabase();
  ColmapDatabase(const ColmapDatabase&) = delete;
  ColmapDatabase& operator=(const ColmapDatabase&) = delete;

  // COLMAP model id (colmap_model.h FindColmapCameraModel), size, parameters in COLMAP's
  // order; `prior_focal_length`: the focal length came from EXIF (COLMAP keeps it fixed
  // longer). Returns the new camera_id (1, 2, ...).
  int64_t AddCamera(int model_id, int64_t width, int64_t height, const std::vector<double>& params,
                    bool prior_focal_length);
  // Returns the new image_id (1, 2, ...). Names must be unique.
  int64_t AddImage(const std::string& name, int64_t camera_id);
  // (N, 2) keypoints in COLMAP's pixel convention (first pixel centre at (0.5, 0.5) =
  // dedode's), stored as float32 N x 2.
  void AddKeypoints(int64_t image_id, const at::Tensor& keypoints);
  // (K, 2) integer matches (row into image_id1's keypoints, row into image_id2's).
  void AddMatches(int64_t image_id1, int64_t image_id2, const at::Tensor& matches);

  void BeginTransaction();
  void CommitTransaction();

  static int64_t PairId(int64_t image_id1, int64_t image_id2);

 private:
  void Exec(const std::string& sql);
  std::string path_;
  sqlite3* db_ = nullptr;
};

}  // namespace dedode::interop
