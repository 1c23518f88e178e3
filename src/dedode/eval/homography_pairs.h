// Image pairs related by a known homography: read from files (HPatches-style H files or
// OpenCV FileStorage) or generated from photos. Homographies map pixel coordinates of
// image 0 to image 1 in OpenCV's convention (first pixel centre at (0, 0)).
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace dedode::eval {

struct HomographyPair {
  std::string name;         // for reports
  cv::Mat image0, image1;   // RGB 8-bit
  cv::Matx33d H;            // image0 -> image1, OpenCV pixel convention
  double rotation_deg = 0;  // generated pairs: the in-plane rotation drawn (degrees, counter-clockwise)
  double zoom = 1;          // generated pairs: the scale drawn (image1 shows image0 magnified by this)
};

// Reads a 3x3 homography: 9 whitespace-separated numbers (HPatches H_1_x files) or an
// OpenCV FileStorage file (.xml/.yml/.yaml) whose first matrix node holds it.
cv::Matx33d ReadHomography(const std::string& path);

struct SyntheticPairOptions {
  int max_side = 640;                        // image0 is resized so its longest side is this
  double max_corner_shift = 0.15;            // random perspective: corner shift, fraction of size
  double max_rotation_deg = 25;              // random in-plane rotation in [-max, max]
  bool full_rotation = false;                // rotation benchmark: uniform in [0, 360) on a square centre crop
  double min_scale = 0.75, max_scale = 1.3;  // random zoom
  bool zoom_benchmark = false;               // scale benchmark: zoom in or out (even odds) by max_zoom^u, u in [0, 1)
                                             // (replaces min_scale / max_scale)
  double max_zoom = 4;                       // the scale benchmark's largest zoom factor
  bool photometric = true;                   // brightness / contrast / gamma / noise on image1
  void Check() const;                        // throws std::invalid_argument naming the bad option
};

// HPatches-like pairs generated from photos: image1 = warp(image0) with a random
// homography and photometric change; deterministic for a given seed.
std::vector<HomographyPair> SyntheticHomographyPairs(const std::vector<std::string>& photos, int num_pairs,
                                                     uint64_t seed, const SyntheticPairOptions& options = {});

}  // namespace dedode::eval
