#include "dedode/models/fused_net.h"

#include <ATen/ATen.h>
#include <c10/core/InferenceMode.h>
#include <gtest/gtest.h>

#include <iostream>

#include "dedode/feature/describe.h"
#include "dedode/feature/keypoints.h"
#include "dedode/io/npy.h"
#include "dedode/kernels/cpu_features.h"
#include "dedode/kernels/depthwise.h"
#include "dedode/kernels/onednn_vgg.h"
#include "dedode/util/test_util.h"

namespace dedode::models {
namespace {

at::Tensor InputBatch() {
  return at::cat({io::ReadNpy(test::Reference("input_A.npy")), io::ReadNpy(test::Reference("input_B.npy"))});
}

// The parity tests pin the direct fp32 engine (the default on AVX-512 CPUs is the Winograd
// encoder; WinogradEncoderKeepsFp32Parity checks that one).
TEST(FusedNetShared, DetectorFp32MatchesOfficial) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  DeDoDeDetector det = LoadDetector(test::Reference("detector_L_random.pth"));
  const FusedNet net = FusedNet::FromDetector(*det, Precision::kFloat32, c10::kCPU, EncoderConv::kDirect);
  const at::Tensor logits = net.Forward(InputBatch());
  const at::Tensor ref = io::ReadNpy(test::Reference("detector_L_logits.npy"));
  const double err = test::MaxAbsDiff(logits, ref);
  std::cout << "[parity] fused fp32 detector L logits: max abs error " << err << "\n";
  EXPECT_LE(err, 1e-3);
  feature::KeypointOptions o;
  o.num_keypoints = 2048;
  const feature::Keypoints k = feature::SampleKeypoints(feature::ScoreMap(logits), o);
  const at::Tensor kref = io::ReadNpy(test::Reference("detector_L_keypoints_A.npy"))[0];
  auto idx = [](const at::Tensor& n) {
    const at::Tensor p = feature::ToPixelCoords(n, 320, 256).floor().to(at::kLong);
    return p.select(1, 1) * 320 + p.select(1, 0);
  };
  EXPECT_GE(at::isin(idx(kref), idx(k.normalized[0])).to(at::kDouble).mean().item<double>(), 0.99);
  // 432.6 GFLOP of VGG + the decoder with each level's block1_ctx folded into the level
  // before (686.4 GFLOP unfolded).
  EXPECT_NEAR(net.ConvFlops(784, 784), 671.3e9, 0.1e9);
  EXPECT_EQ(net.FoldedContextLevels(), 3);
}

// The context fold (fused_net.h, Level::context_folded) against the module's forward, in a
// compact detector where the contexts from level 8 to 4 and from 4 to 2 fold and the one
// from 2 to 1 does not (level 1's hidden width 16 is wider than the 8 context channels it
// receives); random weights and BN statistics, an image size that is not a multiple of the
// coarsest stride.
TEST(FusedNet, FoldedAndUnfoldedContextsEqualTheModuleForward) {
  c10::InferenceMode guard;
  at::manual_seed(5);
  DeDoDeDetector det(CompactDetectorConfig({8, 16, 32, 64}, 2));
  for (auto& item : det->named_buffers()) {
    if (item.key().find("running_var") != std::string::npos) item.value().uniform_(0.5, 2.0);
    if (item.key().find("running_mean") != std::string::npos) item.value().normal_(0, 0.2);
  }
  det->eval();
  const at::Tensor x = at::randn({1, 3, 60, 84});
  const at::Tensor ref = det->forward(x);
  const FusedNet net = FusedNet::FromDetector(*det, Precision::kFloat32, c10::kCPU, EncoderConv::kDirect);
  EXPECT_EQ(net.FoldedContextLevels(), 2);
  const at::Tensor got = net.Forward(x);
  EXPECT_LT(test::MaxAbsDiff(got, ref), 1e-4 * std::max(1.0, ref.abs().max().item<double>()));
}

TEST(FusedNetShared, DescriptorFp32MatchesOfficial) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  DeDoDeDescriptor desc = LoadDescriptor(test::Reference("descriptor_B_random.pth"));
  const FusedNet net = FusedNet::FromDescriptor(*desc, Precision::kFloat32, c10::kCPU, EncoderConv::kDirect);
  const at::Tensor x = io::ReadNpy(test::Reference("input_A.npy"));
  const at::Tensor grid = net.Forward(x);
  const at::Tensor kp = io::ReadNpy(test::Reference("detector_L_keypoints_A.npy"));
  const at::Tensor d = feature::SampleDescriptions(grid, kp);
  const double err = test::MaxAbsDiff(d, io::ReadNpy(test::Reference("descriptor_B_descriptions_A.npy")));
  std::cout << "[parity] fused fp32 descriptor B: max abs error " << err << "\n";
  EXPECT_LE(err, 1e-3);
}

TEST(FusedNetShared, DescribeWithoutGridEqualsSampledGrid) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  // Describe samples the last level before its 1x1 conv and across the upsampling of
  // the level before; it must equal grid_sample of Forward's full grid, and the official
  // descriptions, including points near and past the border (zeros padding).
  DeDoDeDescriptor desc = LoadDescriptor(test::Reference("descriptor_B_random.pth"));
  const FusedNet net = FusedNet::FromDescriptor(*desc, Precision::kFloat32, c10::kCPU, EncoderConv::kDirect);
  const at::Tensor x = InputBatch();
  const at::Tensor kp = io::ReadNpy(test::Reference("detector_L_keypoints_A.npy"));
  const at::Tensor d = net.Describe(x.narrow(0, 0, 1), kp);
  const double err_official = test::MaxAbsDiff(d, io::ReadNpy(test::Reference("descriptor_B_descriptions_A.npy")));
  std::cout << "[parity] fused fp32 descriptor B without the grid: max abs error " << err_official << "\n";
  EXPECT_LE(err_official, 1e-3);
  at::manual_seed(3);
  const at::Tensor pts = at::rand({2, 300, 2}) * 2.04 - 1.02;  // batch of 2, some outside [-1, 1]
  const at::Tensor grid = net.Forward(x);
  const at::Tensor ref = feature::SampleDescriptions(grid.contiguous(), pts);  // at::grid_sampler
  const at::Tensor got = net.Describe(x, pts);
  ASSERT_EQ(got.sizes(), ref.sizes());
  const double err = test::MaxAbsDiff(got, ref);
  std::cout << "[describe] sampled without the grid vs grid_sample of the grid: max abs error " << err
            << " (max |description| " << ref.abs().max().item<double>() << ")\n";
  EXPECT_LE(err, 1e-4 * std::max(1.0, ref.abs().max().item<double>()));
  EXPECT_THROW(net.Describe(x, pts.narrow(0, 0, 1)), std::invalid_argument);  // batch mismatch
  EXPECT_THROW(net.Describe(x, at::zeros({2, 5, 3})), std::invalid_argument);
  DeDoDeDetector det = LoadDetector(test::Reference("detector_L_random.pth"));
  EXPECT_THROW(FusedNet::FromDetector(*det, Precision::kFloat32, c10::kCPU).Describe(x, pts), std::logic_error);
}

TEST(FusedNetShared, Bf16IsCloseToFp32) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  if (!at::hasMKLDNN()) GTEST_SKIP() << "no oneDNN in this libtorch";
  DeDoDeDescriptor desc = LoadDescriptor(test::Reference("descriptor_B_random.pth"));
  const at::Tensor x = io::ReadNpy(test::Reference("input_A.npy"));
  const at::Tensor kp = io::ReadNpy(test::Reference("detector_L_keypoints_A.npy"));
  const at::Tensor d32 = feature::SampleDescriptions(
      FusedNet::FromDescriptor(*desc, Precision::kFloat32, c10::kCPU, EncoderConv::kDirect).Forward(x), kp);
  const at::Tensor d16 =
      feature::SampleDescriptions(FusedNet::FromDescriptor(*desc, Precision::kBFloat16, c10::kCPU).Forward(x), kp);
  const double cos = at::cosine_similarity(d32[0], d16[0], 1).mean().item<double>();
  std::cout << "[bf16] descriptor B mean cosine similarity to fp32: " << cos << "\n";
  EXPECT_GT(cos, 0.99);
  EXPECT_THROW(FusedNet::FromDescriptor(*desc, Precision::kFloat16, c10::kCPU), std::invalid_argument);
}

// Share of the top-2048 keypoints of `a` found at the same pixel in `b`, per image.
std::vector<double> SameTopKeypoints(const FusedNet& a, const FusedNet& b, const at::Tensor& x) {
  feature::KeypointOptions o;
  o.num_keypoints = 2048;
  const auto ka = feature::SampleKeypoints(feature::ScoreMap(a.Forward(x)), o);
  const auto kb = feature::SampleKeypoints(feature::ScoreMap(b.Forward(x)), o);
  auto idx = [&](const at::Tensor& n) {
    const at::Tensor p = feature::ToPixelCoords(n, int(x.size(3)), int(x.size(2))).floor().to(at::kLong);
    return p.select(1, 1) * x.size(3) + p.select(1, 0);
  };
  std::vector<double> same;
  for (int64_t i = 0; i < x.size(0); ++i)
    same.push_back(at::isin(idx(ka.normalized[i]), idx(kb.normalized[i])).to(at::kDouble).mean().item<double>());
  return same;
}

TEST(FusedNetShared, Bf16DetectorKeepsTopKeypoints) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  if (!at::hasMKLDNN()) GTEST_SKIP() << "no oneDNN in this libtorch";
  DeDoDeDetector det = LoadDetector(test::Reference("detector_L_random.pth"));
  const at::Tensor x = InputBatch();
  const FusedNet fp32 = FusedNet::FromDetector(*det, Precision::kFloat32, c10::kCPU, EncoderConv::kDirect);
  const bool winograd = kernels::OneDnnAvailable() && kernels::OneDnnHasWinograd();
  // The default bf16 engine: fp32 Winograd encoder + bf16 decoder where oneDNN has
  // Winograd (the bf16 target is >= 95% of the top keypoints; 97.7% / 98.0% measured), else bf16
  // throughout (first conv fp32): a regression guard at its level (91.7% / 93.6% measured).
  const FusedNet bf16 = FusedNet::FromDetector(*det, Precision::kBFloat16, c10::kCPU);
  std::cout << "[bf16] engine: " << bf16.EngineSummary(256, 320) << "\n";
  const auto same = SameTopKeypoints(fp32, bf16, x);
  for (size_t b = 0; b < same.size(); ++b) {
    std::cout << "[bf16] detector L top-2048 keypoints identical to fp32 (image " << b << "): " << same[b] * 100
              << "%\n";
    EXPECT_GE(same[b], winograd ? 0.95 : 0.88);
  }
  // bf16 throughout, as it runs without Winograd, so that path stays guarded here too.
  const auto direct =
      SameTopKeypoints(fp32, FusedNet::FromDetector(*det, Precision::kBFloat16, c10::kCPU, EncoderConv::kDirect), x);
  for (size_t b = 0; b < direct.size(); ++b) {
    std::cout << "[bf16] bf16 direct encoder: top-2048 identical (image " << b << "): " << direct[b] * 100 << "%\n";
    EXPECT_GE(direct[b], 0.88);
  }
}

TEST(FusedNetShared, WinogradEncoderKeepsFp32Parity) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  if (!kernels::OneDnnAvailable() || !kernels::OneDnnHasWinograd()) GTEST_SKIP() << "no oneDNN Winograd here";
  DeDoDeDetector det = LoadDetector(test::Reference("detector_L_random.pth"));
  const FusedNet net = FusedNet::FromDetector(*det, Precision::kFloat32, c10::kCPU, EncoderConv::kWinograd);
  EXPECT_NE(net.EngineSummary(256, 320).find("winograd"), std::string::npos) << net.EngineSummary(256, 320);
  const at::Tensor logits = net.Forward(InputBatch());
  const double err = test::MaxAbsDiff(logits, io::ReadNpy(test::Reference("detector_L_logits.npy")));
  std::cout << "[parity] fused fp32 Winograd detector L logits: max abs error " << err << "\n";
  EXPECT_LE(err, 1e-3);  // the foundation's tolerance
  const auto same = SameTopKeypoints(FusedNet::FromDetector(*det, Precision::kFloat32, c10::kCPU, EncoderConv::kDirect),
                                     net, InputBatch());
  for (double v : same) EXPECT_GE(v, 0.99);
  DeDoDeDescriptor desc = LoadDescriptor(test::Reference("descriptor_B_random.pth"));
  const FusedNet dnet = FusedNet::FromDescriptor(*desc, Precision::kFloat32, c10::kCPU, EncoderConv::kWinograd);
  const at::Tensor kp = io::ReadNpy(test::Reference("detector_L_keypoints_A.npy"));
  const double derr = test::MaxAbsDiff(dnet.Describe(io::ReadNpy(test::Reference("input_A.npy")), kp),
                                       io::ReadNpy(test::Reference("descriptor_B_descriptions_A.npy")));
  std::cout << "[parity] fused fp32 Winograd descriptor B: max abs error " << derr << "\n";
  EXPECT_LE(derr, 1e-3);
  EXPECT_THROW(ParseEncoderConv("fft"), std::invalid_argument);
}

TEST(DepthwiseKernel, MatchesConv2dIncludingBordersAndTails) {
  c10::InferenceMode guard;
  // Widths 9 (no 16-pixel AVX-512 block), 29 (one block + a 13-pixel tail), channel counts
  // with and without a partial 16-channel slice, a 70 x 150 map of 3 row strips (32 rows
  // each, the last one partial) for every kernel size, 520 channels (33 slices, the last
  // partial), whose ring holds only 32 (k 5) or 16 (k 7) columns: 2 and 3 column tiles, and
  // a 10 x 20 map of 520 channels: one tile per image, so with 2 or more threads its
  // slices are split into groups (items of their own).
  struct Case {
    int C, H, W;
    std::vector<int> ks;
  };
  for (const Case& c : std::vector<Case>{{20, 13, 9, {3, 5}},
                                         {64, 13, 9, {3, 5}},
                                         {32, 13, 29, {3, 5}},
                                         {48, 13, 29, {3, 5}},
                                         {20, 13, 29, {3, 5}},
                                         {32, 70, 150, {1, 3, 5, 7}},
                                         {520, 37, 45, {5, 7}},
                                         {520, 10, 20, {3, 5}}}) {
    const int C = c.C;
    for (int k : c.ks) {
      SCOPED_TRACE("C " + std::to_string(C) + " H " + std::to_string(c.H) + " W " + std::to_string(c.W) + " k " +
                   std::to_string(k));
      const at::Tensor x = at::randn({2, C, c.H, c.W}).contiguous(at::MemoryFormat::ChannelsLast);
      const at::Tensor w = at::randn({C, 1, k, k}), b = at::randn({C});
      const at::Tensor ref = at::conv2d(x.contiguous(), w, b, 1, k / 2, 1, C);
      EXPECT_LT(test::MaxAbsDiff(kernels::DepthwiseConvNhwc(x, w, b, false), ref), 1e-4);
      EXPECT_LT(test::MaxAbsDiff(kernels::DepthwiseConvNhwc(x, w, b, true), ref.relu()), 1e-4);
      const at::Tensor xb = x.to(at::kBFloat16);
      const at::Tensor rb = at::conv2d(xb.to(at::kFloat).contiguous(), w, b, 1, k / 2, 1, C);
      EXPECT_LT(test::MaxAbsDiff(kernels::DepthwiseConvNhwc(xb, w, b, false).to(at::kFloat), rb),
                0.01 * rb.abs().max().item<double>());
      EXPECT_LT(test::MaxAbsDiff(kernels::DepthwiseConvNhwc(xb, w, b, true).to(at::kFloat), rb.relu()),
                0.01 * rb.abs().max().item<double>());
    }
  }
  EXPECT_THROW(kernels::DepthwiseConvNhwc(at::zeros({1, 4, 5, 5}), at::zeros({4, 1, 5, 5}), at::zeros({4}), false),
               std::invalid_argument);  // not channels-last
  const at::Tensor empty = at::zeros({1, 4, 3, 0}).contiguous(at::MemoryFormat::ChannelsLast);
  EXPECT_EQ(kernels::DepthwiseConvNhwc(empty, at::zeros({4, 1, 5, 5}), at::zeros({4}), false).sizes(), empty.sizes());
}

TEST(DepthwiseKernel, PortablePathMatchesTheAvx512One) {
  c10::InferenceMode guard;
  // Machines without AVX-512 run the portable row kernel: the same tiles and packing, the
  // 16 lanes as plain loops. Compared here on a 40-channel map (one column tile, two row
  // strips, a partial slice) and a 520-channel one (several column tiles, k 5 and 7).
  struct Case {
    int C, H, W, k;
  };
  for (const Case& c : std::vector<Case>{{40, 37, 70, 5}, {520, 37, 45, 5}, {520, 20, 40, 7}}) {
    SCOPED_TRACE("C " + std::to_string(c.C) + " k " + std::to_string(c.k));
    const at::Tensor x = at::randn({1, c.C, c.H, c.W}).contiguous(at::MemoryFormat::ChannelsLast);
    const at::Tensor w = at::randn({c.C, 1, c.k, c.k}), b = at::randn({c.C});
    const at::Tensor ref = at::conv2d(x.contiguous(), w, b, 1, c.k / 2, 1, c.C).relu();
    const at::Tensor fast = kernels::DepthwiseConvNhwc(x, w, b, true);
    at::Tensor portable, portable_bf16;
    {
      struct NoAvx512 {  // restored even if a call throws
        NoAvx512() { kernels::internal::Avx512Allowed() = false; }
        ~NoAvx512() { kernels::internal::Avx512Allowed() = true; }
      } no_avx512;
      portable = kernels::DepthwiseConvNhwc(x, w, b, true);
      portable_bf16 = kernels::DepthwiseConvNhwc(x.to(at::kBFloat16), w, b, true).to(at::kFloat);
    }
    EXPECT_LT(test::MaxAbsDiff(fast, ref), 1e-4 * std::max(1.0, ref.abs().max().item<double>()));
    EXPECT_LT(test::MaxAbsDiff(portable, ref), 1e-4 * std::max(1.0, ref.abs().max().item<double>()));
    const at::Tensor rb = at::conv2d(x.to(at::kBFloat16).to(at::kFloat).contiguous(), w, b, 1, c.k / 2, 1, c.C).relu();
    EXPECT_LT(test::MaxAbsDiff(portable_bf16, rb), 0.01 * rb.abs().max().item<double>());
  }
}

}  // namespace
}  // namespace dedode::models

namespace dedode::feature {
namespace {

TEST(Describe, ChannelsLastGatherEqualsGridSample) {
  at::manual_seed(0);
  const at::Tensor grid = at::randn({2, 19, 11, 13});
  const at::Tensor kp = at::rand({2, 50, 2}) * 2.2 - 1.1;  // some outside [-1, 1]: zeros padding
  const at::Tensor a = SampleDescriptions(grid, kp);
  const at::Tensor b = SampleDescriptions(grid.contiguous(at::MemoryFormat::ChannelsLast), kp);
  EXPECT_LT(test::MaxAbsDiff(a, b), 1e-5);
}

}  // namespace
}  // namespace dedode::feature
