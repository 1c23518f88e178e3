#include "dedode/kernels/onednn_vgg.h"

#include <ATen/ATen.h>
#include <c10/core/InferenceMode.h>
#include <gtest/gtest.h>

#include <iostream>
#include <thread>

#include "dedode/util/allocator.h"
#include "dedode/util/test_util.h"

namespace dedode::kernels {
namespace {

// A small VGG-shaped chain: 3 -> 16 (feature, pool) -> 32 -> 32 (feature, pool) -> 48
// (feature; its pool is the last layer's and not run, as in the VGG19 encoder).
std::vector<OneDnnVggLayer> SmallChain() {
  at::manual_seed(11);
  const int64_t ch[] = {3, 16, 32, 32, 48};
  const bool feature[] = {true, false, true, true};
  std::vector<OneDnnVggLayer> layers;
  for (int i = 0; i < 4; ++i) {
    OneDnnVggLayer L;
    L.weight = at::randn({ch[i + 1], ch[i], 3, 3}) / std::sqrt(9.0 * ch[i]) * 1.5;
    L.bias = at::randn({ch[i + 1]}) * 0.2;
    L.feature = feature[i];
    layers.push_back(L);
  }
  return layers;
}

// The same chain with ATen ops (conv2d + ReLU, max_pool2d with floor).
std::vector<at::Tensor> AtenChain(const std::vector<OneDnnVggLayer>& layers, at::Tensor x) {
  std::vector<at::Tensor> out;
  for (size_t i = 0; i < layers.size(); ++i) {
    x = at::conv2d(x, layers[i].weight, layers[i].bias, 1, 1).relu();
    if (layers[i].feature) out.push_back(x);
    if (layers[i].feature && i + 1 < layers.size()) x = at::max_pool2d(x, {2, 2}, {2, 2});
  }
  return out;
}

TEST(OneDnnVgg, MatchesAtenChainDirectAndWinograd) {
  if (!OneDnnAvailable()) GTEST_SKIP() << "built without oneDNN";
  c10::InferenceMode guard;
  const auto layers = SmallChain();
  // Odd sizes: the floor of the pools and Winograd's partial 4x4 tiles at the borders.
  for (auto [h, w] : {std::pair<int64_t, int64_t>{37, 50}, {16, 16}, {7, 5}}) {
    const at::Tensor x = at::randn({2, 3, h, w});
    const auto ref = AtenChain(layers, x);
    for (bool winograd : {false, true}) {
      if (winograd && !OneDnnHasWinograd()) continue;
      OneDnnVggOptions o;
      o.winograd = winograd;
      const OneDnnVgg chain(layers, o);
      const auto got = chain.Run(x);
      ASSERT_EQ(got.size(), ref.size());
      for (size_t i = 0; i < got.size(); ++i) {
        ASSERT_EQ(got[i].sizes(), ref[i].sizes()) << "feature " << i << " at " << h << "x" << w;
        EXPECT_TRUE(got[i].is_contiguous(at::MemoryFormat::ChannelsLast));
        EXPECT_EQ(got[i].scalar_type(), at::kFloat);
        const double scale = ref[i].abs().max().item<double>();
        const double err = test::MaxAbsDiff(got[i], ref[i]);
        // Direct: same maths up to summation order; Winograd F(4x4,3x3): its transforms
        // add ~1e-6 relative error (measured ~3e-7 mean on 64-512 channels).
        EXPECT_LE(err, (winograd ? 2e-5 : 2e-6) * std::max(1.0, scale))
            << (winograd ? "winograd" : "direct") << " feature " << i << " at " << h << "x" << w;
      }
      const std::string plan = chain.Plan(2, h, w);
      std::cout << "[onednn] " << h << "x" << w << ": " << plan << "\n";
      // oneDNN's AVX-512 Winograd takes any channel count (even 3): all four layers use it.
      EXPECT_EQ(plan.find(winograd ? " direct" : " winograd"), std::string::npos) << plan;
      EXPECT_EQ(plan.rfind("conv 0", 0), 0u) << plan;
    }
  }
}

// With the caching allocator a Run gives its scratchpad back when it ends (the decoder
// after it reuses those pages): the live bytes return to what they were, and the next Run
// takes the scratchpad from the cache (no new mapping).
TEST(OneDnnVgg, ScratchpadGoesBackToTheCachingAllocator) {
  if (!OneDnnAvailable() || !OneDnnHasWinograd()) GTEST_SKIP() << "no oneDNN Winograd on this build / CPU";
  if (!util::EnsureCachingAllocator()) GTEST_SKIP() << "caching allocator not installed here (sanitizer build)";
  c10::InferenceMode guard;
  at::manual_seed(3);
  std::vector<OneDnnVggLayer> layers(2);
  for (auto& L : layers) {  // 64 -> 64 at 128x128: a Winograd scratchpad of several MiB
    L.weight = at::randn({64, 64, 3, 3}) * 0.05;
    L.bias = at::zeros({64});
  }
  layers[1].feature = true;
  OneDnnVggOptions o;
  o.winograd = true;
  const OneDnnVgg chain(layers, o);
  const at::Tensor x = at::randn({1, 64, 128, 128});
  const util::CachingAllocatorStats s0 = util::GetCachingAllocatorStats();
  util::ResetPeakLiveBytes();
  chain.Run(x);
  const util::CachingAllocatorStats s1 = util::GetCachingAllocatorStats();
  // What stays live is the chain's transformed weights (2 x 0.6 MB); the scratchpad (~9 MiB,
  // kept live by the old shared arena) went back to the cache.
  EXPECT_LT(s1.live_bytes - s0.live_bytes, size_t(2) << 20);
  chain.Run(x);
  EXPECT_EQ(util::GetCachingAllocatorStats().mapped_blocks, s1.mapped_blocks);  // taken from the cache again
}

TEST(OneDnnVgg, CachedPlansEvictionAndConcurrentRunsGiveTheSameFeatures) {
  if (!OneDnnAvailable()) GTEST_SKIP() << "built without oneDNN";
  c10::InferenceMode guard;
  const auto layers = SmallChain();
  const OneDnnVgg chain(layers, {});
  const at::Tensor x = at::randn({1, 3, 20, 28});
  const auto ref = AtenChain(layers, x);
  auto check = [&](const std::vector<at::Tensor>& got) {
    ASSERT_EQ(got.size(), ref.size());
    for (size_t i = 0; i < got.size(); ++i)
      EXPECT_LE(test::MaxAbsDiff(got[i], ref[i]), 2e-5 * std::max(1.0, ref[i].abs().max().item<double>()));
  };
  check(chain.Run(x));
  check(chain.Run(x));                                                         // cached plan
  for (int64_t s = 8; s < 8 + 6; ++s) chain.Run(at::randn({1, 3, s, s + 3}));  // more shapes than plans kept
  check(chain.Run(x));                                                         // rebuilt after eviction
  ReleaseOneDnnScratch();
  check(chain.Run(x));  // scratchpad allocated again
  // Two threads on one chain: one of them takes its own scratchpad.
  std::vector<at::Tensor> a, b;
  std::thread t1([&] {
    c10::InferenceMode g;
    for (int r = 0; r < 5; ++r) a = chain.Run(x);
  });
  std::thread t2([&] {
    c10::InferenceMode g;
    for (int r = 0; r < 5; ++r) b = chain.Run(at::cat({x, x}));
  });
  t1.join();
  t2.join();
  check(a);
  ASSERT_EQ(b.size(), ref.size());
  for (size_t i = 0; i < b.size(); ++i) {
    EXPECT_LE(test::MaxAbsDiff(b[i][0], ref[i][0]), 2e-5 * std::max(1.0, ref[i].abs().max().item<double>()));
    EXPECT_LE(test::MaxAbsDiff(b[i][1], ref[i][0]), 2e-5 * std::max(1.0, ref[i].abs().max().item<double>()));
  }
}

TEST(OneDnnVgg, Bf16FeaturesAreTheFp32FeaturesRounded) {
  if (!OneDnnAvailable()) GTEST_SKIP() << "built without oneDNN";
  c10::InferenceMode guard;
  const auto layers = SmallChain();
  const at::Tensor x = at::randn({1, 3, 24, 40});
  OneDnnVggOptions o32, o16;
  o16.feature_dtype = at::kBFloat16;
  const auto f32 = OneDnnVgg(layers, o32).Run(x);
  const auto f16 = OneDnnVgg(layers, o16).Run(x);
  ASSERT_EQ(f32.size(), f16.size());
  for (size_t i = 0; i < f32.size(); ++i) {
    EXPECT_EQ(f16[i].scalar_type(), at::kBFloat16);
    EXPECT_TRUE(f16[i].is_contiguous(at::MemoryFormat::ChannelsLast));
    // Only the hand-over is rounded (nearest even, as at::Tensor::to): the chain stays fp32.
    EXPECT_TRUE(at::equal(f16[i], f32[i].to(at::kBFloat16))) << "feature " << i;
  }
}

TEST(OneDnnVgg, RefusesBadChainsAndInputs) {
  if (!OneDnnAvailable()) {
    EXPECT_THROW(OneDnnVgg(SmallChain(), {}), std::runtime_error);
    return;
  }
  auto layers = SmallChain();
  const OneDnnVgg chain(layers, {});
  EXPECT_THROW(chain.Run(at::randn({1, 4, 16, 16})), std::invalid_argument);                  // channels
  EXPECT_THROW(chain.Run(at::randn({1, 3, 16, 16}).to(at::kDouble)), std::invalid_argument);  // dtype
  EXPECT_THROW(chain.Run(at::randn({3, 16, 16})), std::invalid_argument);                     // rank
  EXPECT_THROW(chain.Run(at::randn({1, 3, 3, 3})), std::invalid_argument);                    // too small for 2 pools
  EXPECT_THROW(chain.Plan(1, 3, 3), std::invalid_argument);
  EXPECT_THROW(chain.Run(at::randn({0, 3, 16, 16})), std::invalid_argument);  // empty batch
  auto broken = layers;
  broken[2].weight = at::randn({32, 31, 3, 3});
  EXPECT_THROW(OneDnnVgg(broken, {}), std::invalid_argument);  // 31 inputs after a 32-channel layer
  broken = layers;
  broken[1].bias = at::randn({5});
  EXPECT_THROW(OneDnnVgg(broken, {}), std::invalid_argument);
  broken = layers;
  broken[0].weight = at::randn({16, 3, 5, 5});
  EXPECT_THROW(OneDnnVgg(broken, {}), std::invalid_argument);  // 3x3 only
  OneDnnVggOptions o;
  o.feature_dtype = at::kHalf;
  EXPECT_THROW(OneDnnVgg(layers, o), std::invalid_argument);
  EXPECT_THROW(OneDnnVgg({}, {}), std::invalid_argument);
}

TEST(OneDnnVgg, OwnWinogradWeightTransformEqualsOneDnns) {
  // dedode writes the Winograd-domain weights itself (oneDNN's reorder took 1.3 s of a cold
  // detect + describe); it must give what oneDNN's reorder gives: the VGG's layer shapes at
  // 784x784 (the first one with 3 inputs, padded) and channel counts that are not
  // multiples of the blocks.
  struct Layer {
    int64_t co, ci, side;
  };
  int compared = 0;
  for (const Layer& l : std::vector<Layer>{{64, 3, 784},
                                           {64, 64, 784},
                                           {128, 64, 392},
                                           {256, 128, 196},
                                           {512, 256, 98},
                                           {512, 512, 98},
                                           {40, 24, 196}}) {
    const double err = internal::WinogradWeightTransformError(l.co, l.ci, l.side);
    if (err == -1) GTEST_SKIP() << "no oneDNN Winograd kernel here";
    if (err == -2) {
      std::cout << "[winograd] " << l.co << "x" << l.ci << " at " << l.side << ": another layout, oneDNN's reorder\n";
      continue;
    }
    ++compared;
    std::cout << "[winograd] weights " << l.co << "x" << l.ci << "x3x3 at " << l.side
              << ": max relative difference to oneDNN's reorder " << err << "\n";
    EXPECT_LE(err, 1e-6) << l.co << "x" << l.ci;
  }
  EXPECT_GE(compared, 5);  // the F(4x4, 3x3) layout of every VGG layer at 784x784
}

}  // namespace
}  // namespace dedode::kernels
