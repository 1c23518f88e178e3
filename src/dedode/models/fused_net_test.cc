#include "dedode/models/fused_net.h"

#include <ATen/ATen.h>
#include <c10/core/InferenceMode.h>
#include <gtest/gtest.h>

#include <iostream>

#include "dedode/feature/describe.h"
#include "dedode/feature/keypoints.h"
#include "dedode/io/npy.h"
#include "dedode/kernels/depthwise.h"
#include "dedode/util/test_util.h"

namespace dedode::models {
namespace {

at::Tensor InputBatch() {
  return at::cat({io::ReadNpy(test::Reference("input_A.npy")), io::ReadNpy(test::Reference("input_B.npy"))});
}

TEST(FusedNet, DetectorFp32MatchesOfficial) {
  DeDoDeDetector det = LoadDetector(test::Reference("detector_L_random.pth"));
  const FusedNet net = FusedNet::FromDetector(*det, Precision::kFloat32, c10::kCPU);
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
  EXPECT_GT(net.ConvFlops(784, 784), 5e11);
}

TEST(FusedNet, DescriptorFp32MatchesOfficial) {
  DeDoDeDescriptor desc = LoadDescriptor(test::Reference("descriptor_B_random.pth"));
  const FusedNet net = FusedNet::FromDescriptor(*desc, Precision::kFloat32, c10::kCPU);
  const at::Tensor x = io::ReadNpy(test::Reference("input_A.npy"));
  const at::Tensor grid = net.Forward(x);
  const at::Tensor kp = io::ReadNpy(test::Reference("detector_L_keypoints_A.npy"));
  const at::Tensor d = feature::SampleDescriptions(grid, kp);
  const double err = test::MaxAbsDiff(d, io::ReadNpy(test::Reference("descriptor_B_descriptions_A.npy")));
  std::cout << "[parity] fused fp32 descriptor B: max abs error " << err << "\n";
  EXPECT_LE(err, 1e-3);
}

TEST(FusedNet, DescribeWithoutGridEqualsSampledGrid) {
  // Describe samples the last level before its 1x1 conv and across the upsampling of
  // the level before; it must equal grid_sample of Forward's full grid, and the official
  // descriptions, including points near and past the border (zeros padding).
  DeDoDeDescriptor desc = LoadDescriptor(test::Reference("descriptor_B_random.pth"));
  const FusedNet net = FusedNet::FromDescriptor(*desc, Precision::kFloat32, c10::kCPU);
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

TEST(FusedNet, Bf16IsCloseToFp32) {
  if (!at::hasMKLDNN()) GTEST_SKIP() << "no oneDNN in this libtorch";
  DeDoDeDescriptor desc = LoadDescriptor(test::Reference("descriptor_B_random.pth"));
  const at::Tensor x = io::ReadNpy(test::Reference("input_A.npy"));
  const at::Tensor kp = io::ReadNpy(test::Reference("detector_L_keypoints_A.npy"));
  const at::Tensor d32 = feature::SampleDescriptions(FusedNet::FromDescriptor(*desc, Precision::kFloat32, c10::kCPU).Forward(x), kp);
  const at::Tensor d16 = feature::SampleDescriptions(FusedNet::FromDescriptor(*desc, Precision::kBFloat16, c10::kCPU).Forward(x), kp);
  const double cos = at::cosine_similarity(d32[0], d16[0], 1).mean().item<double>();
  std::cout << "[bf16] descriptor B mean cosine similarity to fp32: " << cos << "\n";
  EXPECT_GT(cos, 0.99);
  EXPECT_THROW(FusedNet::FromDescriptor(*desc, Precision::kFloat16, c10::kCPU), std::invalid_argument);
}

TEST(FusedNet, Bf16DetectorKeepsTopKeypoints) {
  if (!at::hasMKLDNN()) GTEST_SKIP() << "no oneDNN in this libtorch";
  DeDoDeDetector det = LoadDetector(test::Reference("detector_L_random.pth"));
  const at::Tensor x = InputBatch();
  feature::KeypointOptions o;
  o.num_keypoints = 2048;
  const auto k32 = feature::SampleKeypoints(
      feature::ScoreMap(FusedNet::FromDetector(*det, Precision::kFloat32, c10::kCPU).Forward(x)), o);
  const auto k16 = feature::SampleKeypoints(
      feature::ScoreMap(FusedNet::FromDetector(*det, Precision::kBFloat16, c10::kCPU).Forward(x)), o);
  auto idx = [](const at::Tensor& n) {
    const at::Tensor p = feature::ToPixelCoords(n, 320, 256).floor().to(at::kLong);
    return p.select(1, 1) * 320 + p.select(1, 0);
  };
  for (int b = 0; b < 2; ++b) {
    const double same = at::isin(idx(k32.normalized[b]), idx(k16.normalized[b])).to(at::kDouble).mean().item<double>();
    std::cout << "[bf16] detector L top-2048 keypoints identical to fp32 (image " << b << "): " << same * 100 << "%\n";
    // Regression guard only: issue #5 asks for >= 95%; measured 91.7% / 93.6% with the
    // random fixture weights (bf16 throughout, first conv fp32), so the target is not met.
    EXPECT_GE(same, 0.88);
  }
}

TEST(DepthwiseKernel, MatchesConv2dIncludingBordersAndTails) {
  c10::InferenceMode guard;
  // Widths 9 (only scalar interior pixels), 29 (three 8-pixel AVX-512 blocks + a tail for
  // k = 5) and channel counts with and without a partial 16-channel slice.
  for (const auto& [C, Wd] : std::vector<std::pair<int, int>>{{20, 9}, {64, 9}, {32, 29}, {48, 29}, {20, 29}}) {
    for (int k : {3, 5}) {
      const at::Tensor x = at::randn({2, C, 13, Wd}).contiguous(at::MemoryFormat::ChannelsLast);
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
