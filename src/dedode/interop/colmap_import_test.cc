#include "dedode/interop/colmap_import.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <stdexcept>
#include <string>

#include "dedode/interop/features_h5.h"
#include "dedode/interop/matches_h5.h"
#include "dedode/io/h5_file.h"
#include "dedode/util/test_util.h"

namespace dedode::interop {
namespace {

feature::ImageFeatures Features(int64_t n) {
  feature::ImageFeatures f;
  f.keypoints = at::rand({n, 2}) * 60 + 1;
  f.scores = at::ones({n});
  f.descriptions = at::randn({n, 8});
  f.width = f.height = 64;
  return f;
}

// features.h5 with the given keypoint counts per image.
void WriteFeaturesFile(const std::string& path, const std::vector<std::pair<std::string, int64_t>>& images) {
  io::H5File file(path, io::H5File::Mode::kCreate);
  for (const auto& [name, n] : images) WriteFeatures(file, name, Features(n), 64, 64);
  file.Close();
}

// matches.h5 whose matches0 was written for other features (features.h5 extracted again with
// more keypoints, matches.h5 kept: the resume skips pairs by name) is refused by the import,
// not written into the database with indices into other keypoints; the right one imports.
TEST(ColmapImport, MatchesOfOtherFeaturesAreRefused) {
  const std::string dir = test::TempDir();
  {
    io::H5File m(dir + "/matches.h5", io::H5File::Mode::kCreate);
    feature::Matches mm;
    mm.indices = at::tensor({0, 1, 2, 0}, at::kLong).view({2, 2});
    mm.probabilities = at::ones({2});
    WritePairMatches(m, "a.jpg", "b.jpg", mm, 50, 40);
    m.Close();
  }
  WriteFeaturesFile(dir + "/same.h5", {{"a.jpg", 50}, {"b.jpg", 40}});
  const ColmapImportReport ok = ImportToColmap("", dir + "/same.h5", dir + "/matches.h5", {{"a.jpg", "b.jpg"}},
                                               dir + "/ok.db", ColmapImportOptions{});
  EXPECT_EQ(ok.pairs, 1);
  EXPECT_EQ(ok.matches, 2);
  // The pair given the other way round reads the stored order's counts.
  EXPECT_EQ(ImportToColmap("", dir + "/same.h5", dir + "/matches.h5", {{"b.jpg", "a.jpg"}}, dir + "/ba.db",
                           ColmapImportOptions{})
                .matches,
            2);
  WriteFeaturesFile(dir + "/again.h5", {{"a.jpg", 80}, {"b.jpg", 80}});
  test::ExpectError<std::runtime_error>(
      [&] {
        ImportToColmap("", dir + "/again.h5", dir + "/matches.h5", {{"a.jpg", "b.jpg"}}, dir + "/bad.db",
                       ColmapImportOptions{});
      },
      {"matches0 has 50 entries but 'a.jpg' has 80 keypoints", "the matches are of other features"});
  EXPECT_FALSE(std::filesystem::exists(dir + "/bad.db"));
  // Two names with the same hloc key in the given pairs are refused as well.
  WriteFeaturesFile(dir + "/keys.h5", {{"a/b.jpg", 50}, {"a-b.jpg", 50}, {"c.jpg", 40}});
  test::ExpectError<std::runtime_error>(
      [&] {
        ImportToColmap("", dir + "/keys.h5", dir + "/matches.h5", {{"a/b.jpg", "c.jpg"}, {"a-b.jpg", "c.jpg"}},
                       dir + "/keys.db", ColmapImportOptions{});
      },
      {"same hloc pair key"});
}

}  // namespace
}  // namespace dedode::interop
