// hloc's features.h5 layout (hloc/extract_features.py, read by hloc/utils/io.py
// get_keypoints): one group per image, named by the image's path relative to the image
// folder ('/' in the name nests groups), holding
//   keypoints    (N, 2) float32  pixel coordinates in hloc's convention: the centre of the
//                                first pixel is (0, 0), i.e. dedode's coordinates minus 0.5
//                                (attribute "uncertainty": the detection noise in pixels of
//                                the original image, hloc's detection_noise * mean scale)
//   descriptors  (D, N) float32  transposed, as hloc stores them
//   scores       (N,)   float32
//   image_size   (2,)   int64    (width, height) of the original image
//   keypoint_scales (N,) float32 only for multi-scale features (ExtractorOptions::scales):
//                                the pyramid level of each row (dedode's own; hloc ignores it)
// and, written by `dedode extract` / `sfm`, the string attribute "steerer" of descriptors:
// the rotation steerer the descriptor was trained for ("SO2:8" for the bundled S, "C4" for
// B-C4 / G-C4, "none" for upright descriptors; feature::DefaultSteererSpec), which
// `match-pairs --steerer auto` reads. hloc's own files have none.
// `as_half` stores descriptors and scores as float16 like hloc's --as_half; unlike hloc it
// keeps keypoints float32 (float16 has steps of 0.25 px at 512 px and 2 px at 4096 px).
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "dedode/feature/extractor.h"
#include "dedode/io/h5_file.h"

namespace dedode::interop {

struct FeaturesH5Options {
  bool as_half = false;                // descriptors and scores as float16 (hloc --as_half); keypoints stay float32
  std::optional<std::string> steerer;  // the descriptor's steerer spec ("" = none) to record on descriptors;
                                       // nullopt: not recorded (match-pairs --steerer auto then refuses)
  void Check() const;                  // throws std::invalid_argument for a steerer text HDF5 cannot hold
};

// Writes one image's features (dedode conventions, feature::ImageFeatures) as group `name`.
// `detection_noise_px` is the keypoint uncertainty in inference pixels (hloc's model
// detection_noise; 1 for dedode), scaled to the original image for the attribute.
void WriteFeatures(io::H5File& file, const std::string& name, const feature::ImageFeatures& features,
                   int inference_width, int inference_height, const FeaturesH5Options& options = {},
                   double detection_noise_px = 1.0);

// Reads group `name` back into dedode conventions (keypoints + 0.5, descriptions (N, D)
// float32; undefined when the group has no descriptors). Checks every shape against the
// others and bounds N and D.
feature::ImageFeatures ReadFeatures(const io::H5File& file, const std::string& name);

// The steerer recorded for group `name`'s descriptors: "" for none, nullopt when the file
// records nothing (hloc's files, dedode's before 2026-12-21, or no descriptors). Throws
// naming the file for an attribute that is not a short string.
std::optional<std::string> ReadRecordedSteerer(const io::H5File& file, const std::string& name);

// The images a features file holds: the groups that contain a "keypoints" dataset, sorted.
std::vector<std::string> ListFeatureNames(const io::H5File& file);

}  // namespace dedode::interop
