#include "dedode/interop/extract_folder.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <future>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "dedode/io/h5_file.h"
#include "dedode/io/image.h"
#include "dedode/feature/test_small_extractor.h"
#include "dedode/models/load_preset.h"
#include "dedode/util/test_util.h"

namespace dedode::interop {
namespace {

feature::Extractor SmallExtractor() { return test::SmallExtractor(40); }

// ExtractFolder decodes on its own thread, `prefetch` images ahead of the networks: the
// file it writes holds, for every image, exactly what one Extract call on that image gives
// (also run under ThreadSanitizer by scripts/ci/tsan.sh).
TEST(ExtractFolder, TheDecodeThreadGivesTheSingleCallResults) {
  const std::string dir = test::TempDir();
  cv::RNG rng(7);
  std::vector<std::string> names;
  for (int i = 0; i < 7; ++i) {
    cv::Mat im(48 + 8 * i, 80, CV_8UC3);
    rng.fill(im, cv::RNG::UNIFORM, 0, 255);
    names.push_back("im" + std::to_string(i) + ".png");
    ASSERT_TRUE(cv::imwrite(dir + "/" + names.back(), im));
  }
  feature::Extractor ex = SmallExtractor();
  FolderExtractionOptions o;
  o.images_dir = dir;
  o.output = dir + "/features.h5";
  o.prefetch = 3;
  o.commit_every = 2;
  int progress_calls = 0;
  const FolderExtractionReport r = ExtractFolder(ex, o, [&](const FolderExtractionProgress&) { ++progress_calls; });
  EXPECT_EQ(r.extracted, 7);
  EXPECT_TRUE(r.failures.empty());
  EXPECT_EQ(progress_calls, 7);
  io::H5File file(o.output, io::H5File::Mode::kRead);
  ASSERT_EQ(ListFeatureNames(file), names);
  for (const std::string& name : names) {
    const feature::ImageFeatures expected = ex.Extract(io::PrepareImage(dir + "/" + name, ex.options().size));
    const feature::ImageFeatures got = ReadFeatures(file, name);
    EXPECT_LT(test::MaxAbsDiff(got.keypoints, expected.keypoints), 1e-4) << name;
    EXPECT_LT(test::MaxAbsDiff(got.descriptions, expected.descriptions), 1e-6) << name;
  }
}

// A name listed twice is extracted once (it used to be refused by the part file both
// copies landed in, failing every run); an empty folder is a clear error, not an empty run.
TEST(ExtractFolder, RepeatedNamesOnceAndAnEmptyFolderRefused) {
  const std::string dir = test::TempDir();
  cv::Mat im(48, 64, CV_8UC3, cv::Scalar(20, 120, 220));
  cv::circle(im, {30, 20}, 9, cv::Scalar(250, 10, 10), -1);
  ASSERT_TRUE(cv::imwrite(dir + "/a.png", im));
  ASSERT_TRUE(cv::imwrite(dir + "/b.png", 255 - im));
  feature::Extractor ex = SmallExtractor();
  FolderExtractionOptions o;
  o.images_dir = dir;
  o.output = dir + "/features.h5";
  o.names = {"a.png", "b.png", "a.png", "a.png"};
  const FolderExtractionReport r = ExtractFolder(ex, o, nullptr);
  EXPECT_EQ(r.extracted, 2);
  EXPECT_EQ(r.listed, 2);
  EXPECT_EQ(r.repeated, 2);
  EXPECT_EQ(ListFeatureNames(io::H5File(o.output, io::H5File::Mode::kRead)),
            (std::vector<std::string>{"a.png", "b.png"}));
  const std::string empty = dir + "/empty";
  std::filesystem::create_directories(empty);
  FolderExtractionOptions e;
  e.images_dir = empty;
  e.output = dir + "/none.h5";
  test::ExpectError<std::runtime_error>([&] { ExtractFolder(ex, e, nullptr); }, {"extract: no images in"});
  EXPECT_FALSE(std::filesystem::exists(e.output));
}

// Loading the networks on several threads at once (as `dedode match` does) gives the
// weights one load gives.
TEST(ExtractFolder, ConcurrentPresetLoadsGiveTheSameNetworks) {
  models::PresetOptions p;
  p.announce_fallback = false;
  auto detector = std::async(std::launch::async, [&] { return models::LoadDetectorPreset("S", p); });
  auto descriptor = std::async(std::launch::async, [&] { return models::LoadDescriptorPreset("S", p); });
  auto detector2 = std::async(std::launch::async, [&] { return models::LoadDetectorPreset("S", p); });
  const auto d1 = detector.get(), d2 = detector2.get();
  const auto desc = descriptor.get();
  const auto a = d1->named_parameters(), b = d2->named_parameters();
  ASSERT_EQ(a.size(), b.size());
  ASSERT_GT(a.size(), 0u);
  for (const auto& kv : a) EXPECT_TRUE(at::equal(kv.value(), b[kv.key()])) << kv.key();
  EXPECT_GT(desc->named_parameters().size(), 0u);
}

}  // namespace
}  // namespace dedode::interop
