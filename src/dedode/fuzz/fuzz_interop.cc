// libFuzzer target: the readers of the interop layer and the steerer files users hand to
// `match`. The first byte picks the reader: 0 hloc pairs file (interop/pairs.h), 1 hloc
// features.h5 (every leaf group read as an image's features), 2 hloc matches.h5 (every
// leaf group "name0/name1" read as a pair's matches), 3 steerer file (feature/steerer.h, the
// official torch-saved (D, D) tensors), 4 any .h5 given to `dedode merge` (interop/h5_parts.h
// MergeH5Files: every group copied by io::H5File::CopyGroupTo into a scratch output), 5 the
// same file as the base that `dedode merge X Y -o X` and a resumed run's final merge extend
// (AppendToCopyOf: a copy of it opened read-write in a forked child, a small valid group
// added; a crash there is the child's, and the merge falls back to the copy of every group).
#include <ATen/ATen.h>

#include <cstdint>
#include <cstdio>
#include <stdexcept>
#include <string>

#include "dedode/feature/steerer.h"
#include "dedode/fuzz/fuzz_input.h"
#include "dedode/interop/features_h5.h"
#include "dedode/interop/h5_parts.h"
#include "dedode/interop/matches_h5.h"
#include "dedode/interop/pairs.h"
#include "dedode/io/h5_file.h"

namespace {

void Features(const std::string& path) {
  const dedode::io::H5File f(path, dedode::io::H5File::Mode::kRead);
  int n = 0;
  for (const std::string& name : dedode::interop::ListFeatureNames(f)) {
    try {
      (void)dedode::interop::ReadFeatures(f, name).keypoints.numel();
    } catch (const std::exception&) {}
    try {
      (void)dedode::interop::ReadRecordedSteerer(f, name);
    } catch (const std::exception&) {}
    if (++n == 16) break;
  }
}

void Matches(const std::string& path) {
  const dedode::io::H5File f(path, dedode::io::H5File::Mode::kRead);
  int n = 0;
  for (const std::string& group : f.LeafGroups()) {
    const size_t slash = group.rfind('/');
    if (slash == std::string::npos) continue;
    try {
      (void)dedode::interop::ReadPairMatches(f, group.substr(0, slash), group.substr(slash + 1)).found;
    } catch (const std::exception&) {}
    if (++n == 16) break;
  }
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
        (void)dedode::interop::ReadPairsFile(dedode::fuzz::WriteInput(d, n, "pairs.txt")).size();
        break;
      case 1:
        Features(dedode::fuzz::WriteInput(d, n, "features.h5"));
        break;
      case 2:
        Matches(dedode::fuzz::WriteInput(d, n, "matches.h5"));
        break;
      case 3:
        (void)dedode::feature::MakeSteerer(dedode::fuzz::WriteInput(d, n, "steerer.pth"), 8).order;
        break;
      case 4: {
        const std::string in = dedode::fuzz::WriteInput(d, n, "merge_in.h5");
        const std::string out = in.substr(0, in.rfind('/')) + "/merge_out.h5";
        try {
          (void)dedode::interop::MergeH5Files({in}, out, dedode::interop::DuplicateGroups::kKeepFirst).groups;
        } catch (const std::exception&) {}
        std::remove(out.c_str());
        break;
      }
      case 5: {
        const std::string in = dedode::fuzz::WriteInput(d, n, "append_base.h5");
        const std::string dir = in.substr(0, in.rfind('/'));
        const std::string added = dir + "/append_added.h5", out = dir + "/append_out.h5";
        {
          dedode::io::H5File f(added, dedode::io::H5File::Mode::kCreate);
          f.WriteDataset("fuzz/added.jpg/keypoints", at::zeros({4, 2}));
          f.Close();
        }
        try {
          (void)dedode::interop::AppendToCopyOf(in, {added}, out, dedode::interop::DuplicateGroups::kKeepFirst).groups;
        } catch (const std::exception&) {}
        std::remove(out.c_str());
        std::remove(added.c_str());
        break;
      }
    }
  } catch (const std::exception&) {}
  return 0;
}
