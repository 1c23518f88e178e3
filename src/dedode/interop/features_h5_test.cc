#include "dedode/interop/features_h5.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <optional>
#include <stdexcept>

#include "dedode/feature/feature_matcher.h"
#include "dedode/interop/match_pairs.h"
#include "dedode/interop/matches_h5.h"
#include "dedode/test_paths.h"
#include "dedode/util/test_util.h"

namespace dedode::interop {
namespace {

feature::ImageFeatures RandomFeatures(int64_t n, int64_t d, int w, int h, uint64_t seed) {
  at::manual_seed(seed);
  feature::ImageFeatures f;
  f.keypoints = at::rand({n, 2}) * at::tensor({float(w), float(h)});
  f.scores = std::get<0>(at::rand({n}).sort(0, /*descending=*/true));
  f.descriptions = at::randn({n, d});
  f.width = w;
  f.height = h;
  return f;
}

// Runs scripts/ci/read_like_hloc.py (h5py, hloc's get_keypoints / get_matches logic); callers
// skip without h5py (DEDODE_REQUIRE_PYTHON).
nlohmann::json ReadLikeHloc(const std::string& args) {
  std::string out;
  // Debian's python3 with python3-h5py (scripts/install_deps.sh), not a virtualenv's.
  const int rc = test::RunCommand(
      std::string("/usr/bin/python3 ") + DEDODE_SOURCE_DIR + "/scripts/ci/read_like_hloc.py " + args + " 2>&1", &out);
  if (rc != 0 || out.find('{') == std::string::npos) throw std::runtime_error("read_like_hloc.py failed:\n" + out);
  return nlohmann::json::parse(out.substr(out.find('{')));
}

FeaturesH5Options Half() {
  FeaturesH5Options o;
  o.as_half = true;
  return o;
}

FeaturesH5Options WithSteerer(const std::string& spec) {
  FeaturesH5Options o;
  o.steerer = spec;
  return o;
}

TEST(FeaturesH5, RoundTripWithNestedNamesAndManyKeypoints) {
  const std::string dir = test::TempDir(), path = dir + "/features.h5";
  // 40000 keypoints: past hloc's int16 index range.
  const auto a = RandomFeatures(40000, 64, 1600, 1200, 1), b = RandomFeatures(300, 64, 640, 480, 2);
  {
    io::H5File f(path, io::H5File::Mode::kCreate);
    WriteFeatures(f, "sub/dir/a.jpg", a, 800, 600);
    WriteFeatures(f, "b.png", b, 640, 480, Half());
    test::ExpectError<std::invalid_argument>([&] { WriteFeatures(f, "b.png", b, 640, 480); }, {"already in the file"});
    test::ExpectError<std::invalid_argument>([&] { WriteFeatures(f, "x/../y.png", b, 640, 480); },
                                             {"not usable as an HDF5 name"});
    f.Close();
  }
  const io::H5File f(path, io::H5File::Mode::kRead);
  EXPECT_EQ(ListFeatureNames(f), (std::vector<std::string>{"b.png", "sub/dir/a.jpg"}));
  const feature::ImageFeatures ra = ReadFeatures(f, "sub/dir/a.jpg");
  EXPECT_LT(test::MaxAbsDiff(ra.keypoints, a.keypoints), 1e-4);
  EXPECT_TRUE(at::equal(ra.descriptions, a.descriptions));
  EXPECT_TRUE(at::equal(ra.scores, a.scores));
  EXPECT_EQ(ra.width, 1600);
  EXPECT_EQ(ra.height, 1200);
  const feature::ImageFeatures rb = ReadFeatures(f, "b.png");
  EXPECT_LT(test::MaxAbsDiff(rb.descriptions, b.descriptions), 4e-3);  // float16
  EXPECT_GT(test::MaxAbsDiff(rb.descriptions, b.descriptions), 0);
  test::ExpectError<std::runtime_error>([&] { ReadFeatures(f, "sub/dir"); }, {"not in the features file"});

  // hloc's reader: keypoints in its convention (ours - 0.5), float32, the uncertainty
  // attribute scaled to the original image, descriptors transposed.
  DEDODE_REQUIRE_PYTHON("h5py, numpy");
  const nlohmann::json j = ReadLikeHloc(path + " - sub/dir/a.jpg b.png");
  const auto& ja = j["images"]["sub/dir/a.jpg"];
  EXPECT_EQ(ja["n"], 40000);
  EXPECT_EQ(ja["dtype"], "float32");
  EXPECT_NEAR(ja["sum"].get<double>(), (a.keypoints.to(at::kDouble) - 0.5).sum().item<double>(), 1e-3);
  EXPECT_NEAR(ja["first"][0].get<double>(), a.keypoints[0][0].item<float>() - 0.5, 1e-4);
  EXPECT_DOUBLE_EQ(ja["uncertainty"].get<double>(), 2.0);  // 1600/800, 1200/600
  EXPECT_EQ(ja["datasets"]["descriptors"][0], "float32");
  EXPECT_EQ(ja["datasets"]["descriptors"][1], (nlohmann::json{64, 40000}));
  EXPECT_EQ(ja["datasets"]["image_size"], (nlohmann::json{"int64", {2}}));
  EXPECT_EQ(j["images"]["b.png"]["datasets"]["descriptors"][0], "float16");
  EXPECT_EQ(j["images"]["b.png"]["datasets"]["scores"][0], "float16");
  EXPECT_EQ(j["images"]["b.png"]["dtype"], "float32");  // keypoints stay float32 under as_half
}

// Multi-scale features keep their levels through the file (match-pairs picks a level pair
// from them); single-scale files have no keypoint_scales dataset.
TEST(FeaturesH5, KeypointScalesRoundTripAndAreChecked) {
  const std::string path = test::TempDir() + "/pyramid.h5";
  auto a = RandomFeatures(30, 16, 320, 240, 3);
  a.keypoint_scales = at::cat({at::full({20}, 1.0f), at::full({10}, 0.5f)});
  auto b = RandomFeatures(5, 16, 320, 240, 4);
  {
    io::H5File f(path, io::H5File::Mode::kCreate);
    WriteFeatures(f, "a.jpg", a, 320, 240, Half());
    WriteFeatures(f, "b.jpg", b, 320, 240);
    auto bad = b;
    bad.keypoint_scales = at::ones({4});
    test::ExpectError<std::invalid_argument>([&] { WriteFeatures(f, "c.jpg", bad, 320, 240); },
                                             {"keypoint_scales must be (N,) with N = 5"});
    f.Close();
  }
  const io::H5File f(path, io::H5File::Mode::kRead);
  const feature::ImageFeatures ra = ReadFeatures(f, "a.jpg");
  ASSERT_TRUE(ra.keypoint_scales.defined());
  EXPECT_TRUE(at::equal(ra.keypoint_scales, a.keypoint_scales));  // float32 even as half
  EXPECT_FALSE(ReadFeatures(f, "b.jpg").keypoint_scales.defined());
}

// The descriptor's steerer, recorded on descriptors (match-pairs --steerer auto): "none"
// reads back as "", an unrecorded file as nullopt; it survives the group copy of merges;
// other attribute types and bad texts are refused.
TEST(FeaturesH5, RecordedSteererRoundTripsAndIsChecked) {
  const std::string dir = test::TempDir();
  const auto a = RandomFeatures(10, 8, 64, 48, 5);
  {
    io::H5File f(dir + "/f.h5", io::H5File::Mode::kCreate);
    WriteFeatures(f, "steered.jpg", a, 64, 48, WithSteerer("SO2:8"));
    WriteFeatures(f, "upright.jpg", a, 64, 48, WithSteerer(""));
    WriteFeatures(f, "unknown.jpg", a, 64, 48);
    auto no_desc = a;
    no_desc.descriptions = at::Tensor();
    WriteFeatures(f, "nodesc.jpg", no_desc, 64, 48, WithSteerer("C4"));
    WriteFeatures(f, "odd.jpg", a, 64, 48);
    f.WriteAttribute("odd.jpg/descriptors", "steerer", 3.0);  // not a string
    test::ExpectError<std::invalid_argument>([&] { WriteFeatures(f, "bad.jpg", a, 64, 48, WithSteerer("none")); },
                                             {"steerer", "none"});
    test::ExpectError<std::invalid_argument>(
        [&] { f.WriteStringAttribute("steered.jpg/keypoints", "x", std::string(5000, 'a')); }, {"at most 4096"});
    f.WriteStringAttribute("steered.jpg/keypoints", "empty", "");
    io::H5File g(dir + "/g.h5", io::H5File::Mode::kCreate);
    f.CopyGroupTo("steered.jpg", g);
    EXPECT_EQ(ReadRecordedSteerer(g, "steered.jpg"), std::optional<std::string>("SO2:8"));
    EXPECT_EQ(g.ReadStringAttribute("steered.jpg/keypoints", "empty"), std::optional<std::string>(""));
    f.Close();
  }
  const io::H5File f(dir + "/f.h5", io::H5File::Mode::kRead);
  EXPECT_EQ(ReadRecordedSteerer(f, "steered.jpg"), std::optional<std::string>("SO2:8"));
  EXPECT_EQ(ReadRecordedSteerer(f, "upright.jpg"), std::optional<std::string>(""));
  EXPECT_EQ(ReadRecordedSteerer(f, "unknown.jpg"), std::nullopt);
  EXPECT_EQ(ReadRecordedSteerer(f, "nodesc.jpg"), std::nullopt);
  test::ExpectError<std::runtime_error>([&] { ReadRecordedSteerer(f, "odd.jpg"); },
                                        {"odd.jpg/descriptors", "not a string"});
  test::ExpectError<std::runtime_error>([&] { f.ReadStringAttribute("missing.jpg", "steerer"); }, {"no object"});
  EXPECT_TRUE(at::equal(ReadFeatures(f, "steered.jpg").descriptions, a.descriptions));
}

// MatchPairs refuses, before matching any pair, a file whose images come from two
// descriptors: different description dimensions, or different recorded steerers (S's SO2:8
// next to S-upright's none, both 128-d); images recording nothing are compared by dimension.
TEST(MatchPairs, RefusesImagesOfTwoDescriptors) {
  const std::string dir = test::TempDir();
  const auto f64 = RandomFeatures(50, 64, 64, 48, 1), f32 = RandomFeatures(50, 32, 64, 48, 2);
  {
    io::H5File f(dir + "/f.h5", io::H5File::Mode::kCreate);
    WriteFeatures(f, "s1.jpg", f64, 64, 48, WithSteerer("SO2:8"));
    WriteFeatures(f, "s2.jpg", f64, 64, 48, WithSteerer("SO2:8"));
    WriteFeatures(f, "hloc.jpg", f64, 64, 48);  // records nothing
    WriteFeatures(f, "upright.jpg", f64, 64, 48, WithSteerer(""));
    WriteFeatures(f, "small.jpg", f32, 64, 48);
    f.Close();
  }
  const feature::FeatureMatcher matcher{feature::FeatureMatcherOptions{}};
  const std::string in = dir + "/f.h5";
  const PairMatchingReport ok =
      MatchPairs(in, {{"s1.jpg", "s2.jpg"}, {"s2.jpg", "hloc.jpg"}}, dir + "/ok.h5", matcher, PairMatchingOptions{});
  EXPECT_EQ(ok.matched, 2);
  test::ExpectError<std::runtime_error>(
      [&] {
        MatchPairs(in, {{"s1.jpg", "s2.jpg"}, {"hloc.jpg", "upright.jpg"}}, dir + "/m1.h5", matcher, {});
      },
      {"mixes descriptors", "'s1.jpg' records steerer 'SO2:8'", "'upright.jpg' 'none'"});
  test::ExpectError<std::runtime_error>(
      [&] {
        MatchPairs(in, {{"s1.jpg", "small.jpg"}}, dir + "/m2.h5", matcher, {});
      },
      {"mixes descriptors", "64-dimensional", "'small.jpg' 32-dimensional"});
  EXPECT_FALSE(std::filesystem::exists(dir + "/m1.h5"));
  EXPECT_FALSE(std::filesystem::exists(dir + "/m1.h5.lock"));  // refused before the output is touched
  EXPECT_FALSE(std::filesystem::exists(dir + "/m2.h5"));
}

// A pair given again, in either order, is matched and counted once; a resumed run skips
// the pairs done in either order; a pair of one image with itself is refused before the
// output is touched.
TEST(MatchPairs, RepeatedPairsOnceSelfPairsRefused) {
  const std::string dir = test::TempDir(), in = dir + "/f.h5", out = dir + "/m.h5";
  {
    io::H5File f(in, io::H5File::Mode::kCreate);
    WriteFeatures(f, "a.jpg", RandomFeatures(40, 32, 64, 48, 1), 64, 48);
    WriteFeatures(f, "b/c.jpg", RandomFeatures(40, 32, 64, 48, 2), 64, 48);
    WriteFeatures(f, "d.jpg", RandomFeatures(40, 32, 64, 48, 3), 64, 48);
    f.Close();
  }
  const feature::FeatureMatcher matcher{feature::FeatureMatcherOptions{}};
  const PairMatchingReport r = MatchPairs(
      in, {{"a.jpg", "b/c.jpg"}, {"b/c.jpg", "a.jpg"}, {"a.jpg", "d.jpg"}, {"a.jpg", "b/c.jpg"}}, out, matcher, {});
  EXPECT_EQ(r.pairs, 2);
  EXPECT_EQ(r.matched, 2);
  EXPECT_EQ(io::H5File(out, io::H5File::Mode::kRead).LeafGroups(),
            (std::vector<std::string>{"a.jpg/b-c.jpg", "a.jpg/d.jpg"}));
  const PairMatchingReport again = MatchPairs(in, {{"d.jpg", "a.jpg"}, {"b/c.jpg", "d.jpg"}}, out, matcher, {});
  EXPECT_EQ(again.pairs, 2);
  EXPECT_EQ(again.skipped, 1);
  EXPECT_EQ(again.matched, 1);
  test::ExpectError<std::invalid_argument>(
      [&] {
        MatchPairs(in, {{"a.jpg", "d.jpg"}, {"d.jpg", "d.jpg"}}, dir + "/self.h5", matcher, {});
      },
      {"'d.jpg' with itself"});
  EXPECT_FALSE(std::filesystem::exists(dir + "/self.h5.lock"));
}

TEST(MatchesH5, IndicesPastInt16AndBothOrdersAsHlocReadsThem) {
  const std::string dir = test::TempDir(), path = dir + "/matches.h5", feats = dir + "/f.h5";
  {
    io::H5File f(feats, io::H5File::Mode::kCreate);
    WriteFeatures(f, "a/x.jpg", RandomFeatures(5, 8, 64, 64, 3), 64, 64);
    f.Close();
  }
  feature::Matches m;
  // Image 0 has 40000 keypoints, image 1 has 50000: indices up to 49999.
  m.indices = at::stack({at::arange(0, 40000, 7), at::arange(49999, 49999 - 7 * 5715, -7)}, 1);
  m.probabilities = at::rand({m.indices.size(0)});
  {
    io::H5File f(path, io::H5File::Mode::kCreate);
    WritePairMatches(f, "a/x.jpg", "b/y.jpg", m, 40000, 50000);
    feature::Matches bad = m;
    bad.indices = at::tensor(std::vector<int64_t>{0, 50000}).view({1, 2});
    bad.probabilities = at::ones({1});
    test::ExpectError<std::invalid_argument>([&] { WritePairMatches(f, "c", "d", bad, 40000, 50000); }, {"outside"});
    f.Close();
  }
  const io::H5File f(path, io::H5File::Mode::kRead);
  EXPECT_EQ(f.LeafGroups(), (std::vector<std::string>{"a-x.jpg/b-y.jpg"}));
  const PairMatchesRead fwd = ReadPairMatches(f, "a/x.jpg", "b/y.jpg");
  ASSERT_TRUE(fwd.found);
  EXPECT_TRUE(at::equal(fwd.indices, m.indices));
  EXPECT_TRUE(at::equal(fwd.scores, m.probabilities));
  const PairMatchesRead rev = ReadPairMatches(f, "b/y.jpg", "a/x.jpg");
  EXPECT_TRUE(at::equal(rev.indices, m.indices.flip({1})));
  EXPECT_FALSE(ReadPairMatches(f, "a/x.jpg", "c.jpg").found);

  DEDODE_REQUIRE_PYTHON("h5py, numpy");  // hloc's reader (scripts/ci/read_like_hloc.py)
  const nlohmann::json j = ReadLikeHloc(feats + " " + path + " a/x.jpg --pair a/x.jpg b/y.jpg b/y.jpg a/x.jpg");
  for (int r = 0; r < 2; ++r) {
    const auto& p = j["pairs"][r];
    EXPECT_EQ(p["dtype"], "int32");
    EXPECT_EQ(p["k"], m.indices.size(0));
    EXPECT_EQ(p["max1"], r == 0 ? 49999 : 39998);
    EXPECT_EQ(p[r == 0 ? "sum0" : "sum1"], m.indices.select(1, 0).sum().item<int64_t>());
    EXPECT_EQ(p[r == 0 ? "sum1" : "sum0"], m.indices.select(1, 1).sum().item<int64_t>());
  }
}

}  // namespace
}  // namespace dedode::interop
