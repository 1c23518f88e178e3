// hloc's matches.h5 layout (hloc/match_features.py, read by hloc/utils/io.py get_matches):
// one group per pair at NamesToPair(name0, name1) holding
//   matches0          (N0,) int32    index into image 1's keypoints for each keypoint of
//                                    image 0, -1 where unmatched
//   matching_scores0  (N0,) float32  the match probability (0 where unmatched)
// hloc writes matches0 as int16, which wraps past 32767 keypoints (DeDoDe extracts 10k-30k
// and more); int32 is read by the same hloc code (numpy indexes with any integer type).
// hloc stores the scores as float16; float32 here (as_half gives float16).
#pragma once

#include <ATen/core/Tensor.h>

#include <string>

#include "dedode/feature/matcher.h"
#include "dedode/io/h5_file.h"

namespace dedode::interop {

// Writes the matches of (name0, name1): `matches.indices` (K, 2) into image 0's
// `num_keypoints0` keypoints and image 1's `num_keypoints1`.
void WritePairMatches(io::H5File& file, const std::string& name0, const std::string& name1,
                      const feature::Matches& matches, int64_t num_keypoints0, int64_t num_keypoints1,
                      bool as_half = false);

struct PairMatchesRead {
  at::Tensor indices;     // (K, 2) int64: (index into name0's keypoints, index into name1's), as get_matches
  at::Tensor scores;      // (K,) float32
  bool found = false;     // false: the file has neither order of the pair
  bool reversed = false;  // stored as (name1, name0): matches0 runs over name1's keypoints
  int64_t rows = 0;       // length of matches0: the keypoint count of the image it runs over
};

// get_matches: the pair under either order (columns swapped back when stored reversed).
PairMatchesRead ReadPairMatches(const io::H5File& file, const std::string& name0, const std::string& name1);

}  // namespace dedode::interop
