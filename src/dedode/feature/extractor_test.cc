#include "dedode/feature/extractor.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include <iostream>
#include <stdexcept>
#include <thread>
#include <vector>

#include "dedode/feature/describe.h"
#include "dedode/feature/keypoints.h"
#include "dedode/feature/test_small_extractor.h"
#include "dedode/io/npy.h"
#include "dedode/models/load_preset.h"
#include "dedode/util/allocator.h"
#include "dedode/util/test_util.h"

namespace dedode::feature {
namespace {

TEST(ExtractorOptions, CheckNamesTheBadOption) {
  ExtractorOptions o;
  EXPECT_NO_THROW(o.Check());
  o.precision = models::Precision::kFloat16;
  test::ExpectError<std::invalid_argument>([&] { o.Check(); }, {"fp16", "CUDA"});
  o = ExtractorOptions();
  o.reference_engine = true;
  o.precision = models::Precision::kBFloat16;
  test::ExpectError<std::invalid_argument>([&] { o.Check(); }, {"reference engine"});
  o = ExtractorOptions();
  o.size.width = 4;
  test::ExpectError<std::invalid_argument>([&] { o.Check(); }, {"4x784"});
  o = ExtractorOptions();
  o.keypoints.num_keypoints = 0;
  EXPECT_THROW(o.Check(), std::invalid_argument);
  o = ExtractorOptions();
  o.scales = {};
  test::ExpectError<std::invalid_argument>([&] { o.Check(); }, {"scales", "got 0"});
  o.scales = {1, 0.05};
  test::ExpectError<std::invalid_argument>([&] { o.Check(); }, {"[0.125, 4]", "0.05"});
  o.scales = {1, 0.5, 1};
  test::ExpectError<std::invalid_argument>([&] { o.Check(); }, {"1 is given twice"});
  o.scales = {1, 0.71, 0.5};
  EXPECT_NO_THROW(o.Check());
}

Extractor SmallExtractor(bool with_descriptor) { return test::SmallExtractor(50, with_descriptor); }

TEST(ExtractorShared, ResultsAndProfileAreSeparateAndTheFastAllocatorIsTheDefault) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  Extractor ex = SmallExtractor(true);
#if !defined(__SANITIZE_ADDRESS__)
  if (!std::getenv("DEDODE_DEFAULT_MALLOC")) {
    EXPECT_TRUE(util::CachingAllocatorInstalled());
  }
#endif
  const io::PreparedImage im = io::PrepareImage(test::Reference("im_A.jpg"), ex.options().size);
  ExtractionProfile prof;
  const ImageFeatures a = ex.Extract(im, &prof);
  const ImageFeatures b = ex.Extract(im);
  EXPECT_GT(prof.detect_ms, 0);
  EXPECT_GT(prof.describe_ms, 0);
  ASSERT_EQ(a.keypoints.sizes(), (std::vector<int64_t>{50, 2}));
  EXPECT_EQ(a.scores.sizes(), (std::vector<int64_t>{50}));
  EXPECT_EQ(a.descriptions.size(0), 50);
  EXPECT_TRUE(at::equal(a.keypoints, b.keypoints));
  EXPECT_TRUE(at::equal(a.descriptions, b.descriptions));
  EXPECT_EQ(a.width, im.orig_width);
  // Scores descend; normalised keypoints map back to the pixels.
  EXPECT_TRUE(at::all(a.scores.slice(0, 1) <= a.scores.slice(0, 0, -1)).item<bool>());
  const at::Tensor n = NormalizedKeypoints(a);
  EXPECT_LT(test::MaxAbsDiff(ToPixelCoords(n, a.width, a.height), a.keypoints), 1e-3);
  EXPECT_TRUE(at::all(n.abs() <= 1).item<bool>());
}

// Modules moved in lose their VGG + decoder weights to the fused engine's copies; modules
// someone else still holds (or with the option off) keep them; the features are the same.
TEST(ExtractorShared, FreesTheWeightsOfModulesItAloneHolds) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  models::PresetOptions p;
  p.announce_fallback = false;
  ExtractorOptions o;
  o.size.width = o.size.height = 64;
  o.keypoints.num_keypoints = 50;
  auto numel = [](torch::nn::Module& m) {
    int64_t n = 0;
    for (const at::Tensor& t : m.parameters()) n += t.numel();
    return n;
  };
  const io::PreparedImage im = io::PrepareImage(test::Reference("im_A.jpg"), o.size);
  models::DeDoDeDetector kept = models::LoadDetectorPreset("S", p);
  models::DeDoDeDescriptor kept_desc = models::LoadDescriptorPreset("S", p);
  const int64_t det_numel = numel(*kept), desc_numel = numel(*kept_desc);
  ASSERT_GT(det_numel, 0);
  Extractor shared(kept, kept_desc, o);  // copies: the caller still holds the modules
  EXPECT_EQ(numel(*kept), det_numel);
  EXPECT_EQ(numel(*kept_desc), desc_numel);
  ExtractorOptions keep_opt = o;
  keep_opt.release_module_weights = false;
  models::DeDoDeDetector moved = models::LoadDetectorPreset("S", p);
  models::VGG19 watch_encoder = moved->encoder;  // a handle on a submodule sees the release
  models::DeDoDeDescriptor moved_desc = models::LoadDescriptorPreset("S", p);
  models::Decoder watch_decoder = moved_desc->decoder;
  Extractor released(std::move(moved), std::move(moved_desc), o);
  EXPECT_EQ(numel(*watch_encoder), 0);
  EXPECT_EQ(numel(*watch_decoder), 0);
  models::DeDoDeDetector moved_kept = models::LoadDetectorPreset("S", p);
  models::VGG19 watch_kept = moved_kept->encoder;
  Extractor unreleased(std::move(moved_kept), models::LoadDescriptorPreset("S", p), keep_opt);
  EXPECT_GT(numel(*watch_kept), 0);
  const ImageFeatures a = shared.Extract(im), b = released.Extract(im), c = unreleased.Extract(im);
  EXPECT_TRUE(at::equal(a.keypoints, b.keypoints));
  EXPECT_TRUE(at::equal(a.descriptions, b.descriptions));
  EXPECT_TRUE(at::equal(a.descriptions, c.descriptions));
}

// Thread safety: one Extractor (and a copy of it) used from four threads at once gives
// exactly what one thread gets, and so does a second, independent Extractor running
// concurrently (the process-wide caching allocator is shared).
TEST(ExtractorShared, ConcurrentCallsGiveTheSingleThreadResults) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  Extractor ex = SmallExtractor(true);
  Extractor other = SmallExtractor(true);
  const std::vector<io::PreparedImage> images{io::PrepareImage(test::Reference("im_A.jpg"), ex.options().size),
                                              io::PrepareImage(test::Reference("im_B.jpg"), ex.options().size)};
  std::vector<ImageFeatures> expected;
  for (const auto& im : images) expected.push_back(ex.Extract(im));
  const at::Tensor kp = expected[0].keypoints.slice(0, 0, 10);
  const at::Tensor expected_desc = ex.Describe(images[1], kp);
  std::vector<std::string> errors(4);
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t)
    threads.emplace_back([&, t] {
      Extractor copy = ex;  // copies share the networks and the lock
      Extractor& e = t == 3 ? other : (t == 2 ? copy : ex);
      for (int round = 0; round < 3; ++round) {
        const size_t k = size_t(t + round) % images.size();
        const ImageFeatures f = e.Extract(images[k]);
        if (!at::equal(f.keypoints, expected[k].keypoints) || !at::equal(f.descriptions, expected[k].descriptions))
          errors[t] = "thread " + std::to_string(t) + " round " + std::to_string(round) + ": different features";
        if (!at::equal(e.Describe(images[1], kp), expected_desc))
          errors[t] = "thread " + std::to_string(t) + ": different descriptions";
      }
    });
  for (auto& th : threads) th.join();
  for (const std::string& e : errors) EXPECT_EQ(e, "");
}

TEST(Extractor, RefusesInputsThatAreNotPreparedImages) {
  Extractor ex = SmallExtractor(false);
  io::PreparedImage bad;
  test::ExpectError<std::invalid_argument>([&] { ex.Extract(bad); }, {"prepared (1, 3, H, W) image"});
  bad.tensor = at::zeros({1, 1, 64, 64});
  bad.orig_width = bad.orig_height = 64;
  test::ExpectError<std::invalid_argument>([&] { ex.Extract(bad); }, {"[1, 1, 64, 64]"});
}

// Per-call keypoint options (the Python module's num_keypoints=...) and a description-only
// extractor (an empty detector holder: the official package's separate descriptor object).
TEST(Extractor, PerCallKeypointsAndDescriptionOnly) {
  Extractor ex = SmallExtractor(true);
  at::manual_seed(5);
  io::PreparedImage im;
  im.tensor = at::randn({1, 3, 64, 64});
  im.orig_width = 128;
  im.orig_height = 96;
  const ImageFeatures a = ex.Extract(im);
  KeypointOptions k = ex.options().keypoints;
  k.num_keypoints = 20;
  const ImageFeatures b = ex.Extract(im, k);
  ASSERT_EQ(a.keypoints.size(0), 50);
  ASSERT_EQ(b.keypoints.size(0), 20);
  EXPECT_TRUE(at::equal(b.keypoints, a.keypoints.narrow(0, 0, 20)));  // top-20 of the top-50
  k.num_keypoints = 0;
  test::ExpectError<std::invalid_argument>([&] { ex.Extract(im, k); }, {"num_keypoints"});
  models::PresetOptions p;
  p.announce_fallback = false;
  ExtractorOptions o = ex.options();
  Extractor describe_only(models::DeDoDeDetector(nullptr), models::LoadDescriptorPreset("S", p), o);
  EXPECT_FALSE(describe_only.has_detector());
  EXPECT_TRUE(describe_only.has_descriptor());
  EXPECT_TRUE(ex.has_detector());
  const at::Tensor d = describe_only.Describe(im, a.keypoints);
  EXPECT_LT(test::MaxAbsDiff(d, a.descriptions), 1e-4);
  test::ExpectError<std::invalid_argument>([&] { describe_only.Extract(im); }, {"no detector"});
  test::ExpectError<std::invalid_argument>([&] { Extractor(models::DeDoDeDetector(nullptr), std::nullopt, o); },
                                           {"neither a detector nor a descriptor"});
}

// Extractor::Dense against the official code's dense outputs (fixtures/reference: the
// logits, the score map and a probe of B's grid), in both engines; the grid sampled at
// keypoints equals Describe (the fused engine samples without building the grid).
TEST(ExtractorShared, DenseOutputsMatchTheOfficialMaps) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  io::PreparedImage im;
  im.tensor = io::ReadNpy(test::Reference("input_A.npy"));
  im.orig_width = 320;
  im.orig_height = 256;
  const at::Tensor ref_logits = io::ReadNpy(test::Reference("detector_L_logits.npy"))[0][0];
  const at::Tensor ref_scores = io::ReadNpy(test::Reference("detector_L_scoremap.npy"))[0];
  const at::Tensor ref_probe = io::ReadNpy(test::Reference("descriptor_B_grid_A_8x8.npy"))[0];
  for (bool reference : {false, true}) {
    SCOPED_TRACE(reference ? "reference engine" : "fused engine");
    ExtractorOptions o;
    o.size.width = 320;
    o.size.height = 256;
    o.keypoints.num_keypoints = 512;
    o.reference_engine = reference;
    Extractor ex(models::LoadDetector(test::Reference("detector_L_random.pth")),
                 models::LoadDescriptor(test::Reference("descriptor_B_random.pth")), o);
    const DenseFeatures d = ex.Dense(im);
    ASSERT_EQ(d.logits.sizes(), (std::vector<int64_t>{256, 320}));
    ASSERT_EQ(d.score_map.sizes(), (std::vector<int64_t>{256, 320}));
    ASSERT_EQ(d.descriptions.sizes(), (std::vector<int64_t>{256, 256, 320}));
    const double logit_err = test::MaxAbsDiff(d.logits, ref_logits);
    EXPECT_LE(logit_err, 1e-3);
    EXPECT_GT(ref_logits.std().item<double>(), 0.1);  // not a flat map
    // The score map's entries are ~1 / (H W): compare relative to its largest value.
    const double score_err = test::MaxAbsDiff(d.score_map, ref_scores) / ref_scores.max().item<double>();
    EXPECT_LE(score_err, 1e-3);
    EXPECT_NEAR(d.score_map.sum().item<double>(), 1.0, 1e-4);
    const at::Tensor probe = d.descriptions.slice(1, 0, 256, 32).slice(2, 0, 320, 40);
    const double probe_err = test::MaxAbsDiff(probe, ref_probe);
    EXPECT_LE(probe_err, 1e-3);
    std::cout << "[parity] Extractor::Dense (" << (reference ? "reference" : "fused") << "): logits " << logit_err
              << ", score map (relative) " << score_err << ", grid probe " << probe_err << "\n";
    // Sampling the dense grid at the extracted keypoints gives Extract's descriptions.
    const ImageFeatures f = ex.Extract(im);
    const at::Tensor sampled = SampleDescriptions(d.descriptions.unsqueeze(0), NormalizedKeypoints(f).unsqueeze(0))[0];
    EXPECT_LT(test::MaxAbsDiff(sampled, f.descriptions), 1e-4);
    // One network at a time.
    const DenseFeatures only_detector = ex.Dense(im, DenseOptions{true, false});
    EXPECT_TRUE(only_detector.logits.defined());
    EXPECT_FALSE(only_detector.descriptions.defined());
    EXPECT_TRUE(at::equal(only_detector.logits, d.logits));
  }
}

TEST(Extractor, DenseNeedsANetworkToRun) {
  Extractor detect_only = SmallExtractor(false);
  io::PreparedImage im;
  im.tensor = at::randn({1, 3, 64, 64});
  im.orig_width = im.orig_height = 64;
  const DenseFeatures d = detect_only.Dense(im);
  EXPECT_EQ(d.logits.sizes(), (std::vector<int64_t>{64, 64}));
  EXPECT_FALSE(d.descriptions.defined());
  test::ExpectError<std::invalid_argument>(
      [&] {
        detect_only.Dense(im, DenseOptions{false, true});
      },
      {"nothing to compute", "the descriptor", "a detector only"});
  test::ExpectError<std::invalid_argument>([&] { detect_only.Dense(im, DenseOptions{false, false}); }, {"neither"});
  io::PreparedImage bad;
  bad.tensor = at::zeros({1, 1, 64, 64});
  test::ExpectError<std::invalid_argument>([&] { detect_only.Dense(bad); }, {"[1, 1, 64, 64]"});
}

// ExtractWithDense: Extract's keypoints and scores and Dense's maps and grid, from one pass
// of each network; its descriptions are the grid's samples (Extract's within 1e-4 in the
// fused engine, identical in the reference engine, which samples the grid too).
TEST(Extractor, ExtractWithDenseIsExtractAndDenseInOnePass) {
  at::manual_seed(11);
  io::PreparedImage im;
  im.tensor = at::randn({1, 3, 64, 64});
  im.orig_width = 128;
  im.orig_height = 96;
  for (const bool reference : {false, true}) {
    models::PresetOptions p;
    p.announce_fallback = false;
    ExtractorOptions o;
    o.size.width = o.size.height = 64;
    o.keypoints.num_keypoints = 50;
    o.reference_engine = reference;
    Extractor ex(models::LoadDetectorPreset("S", p), models::LoadDescriptorPreset("S", p), o);
    const ImageFeatures a = ex.Extract(im);
    const DenseFeatures d = ex.Dense(im);
    for (const DenseOptions& which : {DenseOptions{true, true}, DenseOptions{true, false}, DenseOptions{false, true}}) {
      DenseFeatures got;
      got.logits = at::ones({1});  // overwritten: undefined where not asked for
      const ImageFeatures b = ex.ExtractWithDense(im, which, &got);
      EXPECT_TRUE(at::equal(b.keypoints, a.keypoints)) << reference;
      EXPECT_TRUE(at::equal(b.scores, a.scores)) << reference;
      if (reference || !which.descriptor)
        EXPECT_TRUE(at::equal(b.descriptions, a.descriptions)) << reference;
      else
        EXPECT_LT(test::MaxAbsDiff(b.descriptions, a.descriptions), 1e-4);
      EXPECT_EQ(got.logits.defined(), which.detector);
      EXPECT_EQ(got.descriptions.defined(), which.descriptor);
      if (which.detector) {
        EXPECT_TRUE(at::equal(got.logits, d.logits)) << reference;
        EXPECT_TRUE(at::equal(got.score_map, d.score_map)) << reference;
      }
      if (which.descriptor) {
        EXPECT_TRUE(at::equal(got.descriptions, d.descriptions)) << reference;
        // The descriptions are the grid's samples at the keypoints.
        const at::Tensor n = ToNormalizedCoords(b.keypoints, b.width, b.height).unsqueeze(0);
        EXPECT_LT(test::MaxAbsDiff(SampleDescriptions(got.descriptions.unsqueeze(0), n)[0], b.descriptions), 1e-5);
      }
    }
  }
  Extractor ex = SmallExtractor(true);
  test::ExpectError<std::invalid_argument>([&] { ex.ExtractWithDense(im, DenseOptions{}, nullptr); }, {"null"});
  DenseFeatures none;
  test::ExpectError<std::invalid_argument>(
      [&] {
        ex.ExtractWithDense(im, DenseOptions{false, false}, &none);
      },
      {"no dense output", "neither"});
  Extractor detect_only = SmallExtractor(false);
  test::ExpectError<std::invalid_argument>(
      [&] {
        detect_only.ExtractWithDense(im, DenseOptions{false, true}, &none);
      },
      {"has none"});
  models::PresetOptions p;
  p.announce_fallback = false;
  ExtractorOptions o = ex.options();
  o.scales = {1, 0.5};
  Extractor pyramid(models::LoadDetectorPreset("S", p), models::LoadDescriptorPreset("S", p), o);
  DenseFeatures d;
  test::ExpectError<std::invalid_argument>([&] { pyramid.ExtractWithDense(im, DenseOptions{}, &d); },
                                           {"single-scale", "then Dense"});
}

// The pyramid (ExtractorOptions::scales): each level's rows are that scale's single-scale
// extraction, the levels one after the other.
TEST(Extractor, MultiScaleStacksTheSingleScaleExtractions) {
  models::PresetOptions p;
  p.announce_fallback = false;
  const auto make = [&](int side, std::vector<double> scales) {
    ExtractorOptions o;
    o.size.width = o.size.height = side;
    o.keypoints.num_keypoints = 50;
    o.scales = std::move(scales);
    return Extractor(models::LoadDetectorPreset("S", p), models::LoadDescriptorPreset("S", p), o);
  };
  cv::Mat rgb(96, 128, CV_8UC3);
  cv::theRNG().state = 7;
  cv::randu(rgb, 0, 255);
  cv::GaussianBlur(rgb, rgb, cv::Size(5, 5), 1.5);
  Extractor pyramid = make(64, {1, 0.5});
  Extractor full = make(64, {1}), half = make(32, {1});
  const ImageFeatures m = pyramid.Extract(io::PrepareImage(rgb, pyramid.options().size));
  const ImageFeatures a = full.Extract(io::PrepareImage(rgb, full.options().size));
  const ImageFeatures b = half.Extract(io::PrepareImage(rgb, half.options().size));
  EXPECT_FALSE(a.keypoint_scales.defined());
  ASSERT_TRUE(m.keypoint_scales.defined());
  ASSERT_EQ(m.keypoints.size(0), 100);
  ASSERT_EQ(m.descriptions.size(0), 100);
  EXPECT_EQ(m.width, 128);
  EXPECT_TRUE(at::equal(m.keypoint_scales, at::cat({at::full({50}, 1.0f), at::full({50}, 0.5f)})));
  // Scale 1: exactly the single-scale rows; scale 0.5: the 32x32 extraction.
  EXPECT_TRUE(at::equal(m.keypoints.narrow(0, 0, 50), a.keypoints));
  EXPECT_TRUE(at::equal(m.scores.narrow(0, 0, 50), a.scores));
  EXPECT_TRUE(at::equal(m.descriptions.narrow(0, 0, 50), a.descriptions));
  EXPECT_LT(test::MaxAbsDiff(m.keypoints.narrow(0, 50, 50), b.keypoints), 1e-4);
  EXPECT_LT(test::MaxAbsDiff(m.scores.narrow(0, 50, 50), b.scores), 1e-7);
  EXPECT_LT(test::MaxAbsDiff(m.descriptions.narrow(0, 50, 50), b.descriptions), 1e-5);
  // A pyramid needs the decoded image; a prepared tensor alone is refused.
  io::PreparedImage bare = io::PrepareImage(rgb, pyramid.options().size);
  bare.rgb = cv::Mat();
  test::ExpectError<std::invalid_argument>([&] { pyramid.Extract(bare); }, {"multi-scale", "PreparedImage::rgb"});
}

}  // namespace
}  // namespace dedode::feature
