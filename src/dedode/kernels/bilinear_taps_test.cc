#include "dedode/kernels/bilinear_taps.h"

#include <ATen/ATen.h>
#include <c10/core/InferenceMode.h>
#include <gtest/gtest.h>

#include <cmath>

#include "dedode/util/test_util.h"

namespace dedode::kernels {
namespace {

// grid_sample(bilinear, zeros, align_corners=False) as (B, K, C).
at::Tensor GridSample(const at::Tensor& grid, const at::Tensor& kp) {
  return at::grid_sampler(grid.contiguous(), kp.unsqueeze(1), 0, 0, false).squeeze(2).transpose(1, 2);
}

TEST(BilinearTaps, GatherEqualsGridSampleInsideAndOutside) {
  c10::InferenceMode guard;
  at::manual_seed(1);
  const at::Tensor grid = at::randn({2, 7, 9, 12}).contiguous(at::MemoryFormat::ChannelsLast);
  at::Tensor kp = at::rand({2, 400, 2}) * 2.4 - 1.2;  // about 1/6 outside [-1, 1]
  kp[0][0] = at::tensor({-1.0f, -1.0f});              // exact corners and pixel centres
  kp[0][1] = at::tensor({1.0f, 1.0f});
  kp[1][2] = at::tensor({1.0f / 12 - 1, 1.0f / 9 - 1});
  const BilinearTaps taps = GridSampleTaps(kp, 9, 12);
  EXPECT_EQ(taps.weight.sizes(), (at::IntArrayRef{2, 400, 4}));
  EXPECT_LT(test::MaxAbsDiff(GatherTaps(grid, taps), GridSample(grid, kp)), 1e-5);
  EXPECT_LT(test::MaxAbsDiff(TapWeightSum(taps), GridSample(at::ones({2, 1, 9, 12}), kp).squeeze(2)), 1e-6);
  EXPECT_TRUE((taps.y >= 0).all().item<bool>() && (taps.y < 9).all().item<bool>());
  EXPECT_TRUE((taps.x >= 0).all().item<bool>() && (taps.x < 12).all().item<bool>());
  // bf16 grids are read as float.
  const at::Tensor gb = grid.to(at::kBFloat16);
  EXPECT_LT(test::MaxAbsDiff(GatherTaps(gb, taps), GridSample(gb.to(at::kFloat), kp)), 1e-5);
}

TEST(BilinearTaps, ComposedUpsamplingEqualsSamplingTheUpsampledGrid) {
  c10::InferenceMode guard;
  at::manual_seed(2);
  // Exact halvings (the decoder), odd sizes and non-integer ratios.
  const std::vector<std::array<int64_t, 4>> cases = {{8, 10, 16, 20}, {49, 49, 98, 98}, {5, 7, 11, 13},
                                                     {37, 3, 98, 4},  {6, 6, 6, 6},     {1, 1, 4, 5}};
  for (const auto& [h, w, H, W] : cases) {
    const at::Tensor coarse = at::randn({2, 5, h, w}).contiguous(at::MemoryFormat::ChannelsLast);
    const at::Tensor up = at::upsample_bilinear2d(coarse.contiguous(), {H, W}, false);
    const at::Tensor kp = at::rand({2, 300, 2}) * 2.2 - 1.1;
    const BilinearTaps taps = ComposeUpsampleTaps(GridSampleTaps(kp, H, W), H, W, h, w);
    EXPECT_EQ(taps.weight.size(2), 16);
    EXPECT_LT(test::MaxAbsDiff(GatherTaps(coarse, taps), GridSample(up, kp)), 2e-5)
        << h << "x" << w << " -> " << H << "x" << W;
  }
}

TEST(BilinearTaps, ManyPointsAreGatheredInChunks) {
  c10::InferenceMode guard;
  const at::Tensor grid = at::randn({1, 256, 20, 20}).contiguous(at::MemoryFormat::ChannelsLast);
  const at::Tensor kp = at::rand({1, 40000, 2}) * 2 - 1;  // > one chunk of 16-tap rows
  const BilinearTaps taps = ComposeUpsampleTaps(GridSampleTaps(kp, 40, 40), 40, 40, 20, 20);
  const at::Tensor up = at::upsample_bilinear2d(grid.contiguous(), {40, 40}, false);
  EXPECT_LT(test::MaxAbsDiff(GatherTaps(grid, taps), GridSample(up, kp)), 1e-4);
}

TEST(BilinearTaps, BadShapesAreClearErrors) {
  EXPECT_THROW(GridSampleTaps(at::zeros({3, 2}), 4, 4), std::invalid_argument);
  EXPECT_THROW(GridSampleTaps(at::zeros({1, 3, 3}), 4, 4), std::invalid_argument);
  EXPECT_THROW(GridSampleTaps(at::zeros({1, 3, 2}), 0, 4), std::invalid_argument);
  EXPECT_THROW(GridSampleTaps(at::full({1, 3, 2}, NAN), 4, 4), std::invalid_argument);
  EXPECT_EQ(GatherTaps(at::zeros({1, 3, 4, 4}), GridSampleTaps(at::zeros({1, 0, 2}), 4, 4)).sizes(),
            (at::IntArrayRef{1, 0, 3}));  // no points
  const BilinearTaps t = GridSampleTaps(at::zeros({1, 3, 2}), 4, 4);
  EXPECT_THROW(ComposeUpsampleTaps(t, 4, 4, 8, 8), std::invalid_argument);      // not an upsampling
  EXPECT_THROW(GatherTaps(at::zeros({2, 3, 4, 4}), t), std::invalid_argument);  // batch mismatch
  EXPECT_THROW(GatherTaps(at::zeros({3, 4, 4}), t), std::invalid_argument);
  BilinearTaps bad = t;
  bad.x = t.x + 4;  // one past the right edge
  EXPECT_THROW(GatherTaps(at::zeros({1, 3, 4, 4}), bad), std::invalid_argument);
}

}  // namespace
}  // namespace dedode::kernels
