// A COLMAP database from hloc-layout files (hloc/reconstruction.py's import_images /
// import_features / import_matches, without hloc): one camera per image (or one shared)
// with the EXIF focal length when the photo has one (exif_focal.h) and COLMAP's default
// 1.2 * max(width, height) otherwise, principal point at the image centre; the keypoints
// in COLMAP's convention (= dedode's: first pixel centre at (0.5, 0.5)); the matches of
// every pair. Geometric verification and mapping are COLMAP's (`colmap matches_importer`,
// `colmap mapper`; `dedode sfm` runs them).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "dedode/interop/pairs.h"

namespace dedode::interop {

struct ColmapImportOptions {
  std::string camera_model = "SIMPLE_RADIAL";  // SIMPLE_PINHOLE | PINHOLE | SIMPLE_RADIAL | RADIAL | OPENCV
  bool single_camera = false;                  // one camera shared by all images (all must have one size)
  double default_focal_factor = 1.2;           // focal = factor * max(W, H) without EXIF (COLMAP's default)
  std::string known_cameras;                   // a COLMAP model (text or binary) whose cameras, matched by image
                                               // name, are used as given (calibrated rigs); empty: estimate
  bool overwrite = false;                      // replace an existing database
  void Check() const;                          // throws std::invalid_argument naming the bad option
};

struct ColmapImportReport {
  int64_t images = 0, cameras = 0;
  int64_t exif_focals = 0;    // images whose focal length came from EXIF
  int64_t known_cameras = 0;  // images whose camera came from ColmapImportOptions::known_cameras
  int64_t pairs = 0;          // pairs with matches written
  int64_t matches = 0;        // matches written
  bool stopped = false;  // a stop signal (util/interrupt.h) abandoned the import: nothing was written (an
                         // existing database is untouched) and the counts are what was read so far
};

// Writes `database` (a temporary file renamed at the end) with every image of
// `features_path` and the matches of `pairs` from `matches_path`; with `pairs` empty,
// every pair in the matches file (its keys mapped back to the image names; refused when
// two names collide under hloc's '/' -> '-' rule). `images_dir` is read for EXIF only
// (empty: no EXIF).
// Under a util::StopSignals guard a SIGINT / SIGTERM abandons it (report.stopped): the
// temporary database is removed and `database` is left as it was.
ColmapImportReport ImportToColmap(const std::string& images_dir, const std::string& features_path,
                                  const std::string& matches_path, const std::vector<ImagePair>& pairs,
                                  const std::string& database, const ColmapImportOptions& options = {});

}  // namespace dedode::interop
