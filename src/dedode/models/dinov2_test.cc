#include "dedode/models/dinov2.h"

#include <ATen/ATen.h>
#include <c10/core/InferenceMode.h>
#include <gtest/gtest.h>

#include <iostream>

#include "dedode/io/npy.h"
#include "dedode/util/test_util.h"

namespace dedode::models {
namespace {

TEST(DinoV2Shared, TinyParityWithOfficial) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  c10::InferenceMode guard;
  // The fixture's tiny ViT (embed 64, depth 2, 4 heads): heads are not in the weights.
  DinoV2 vit = LoadDinoV2(test::Reference("dinov2_tiny_random.pth"), /*num_heads=*/4);
  EXPECT_EQ(vit->config().embed_dim, 64);
  EXPECT_EQ(vit->config().depth, 2);
  EXPECT_EQ(vit->config().img_size, 518);
  const at::Tensor x = io::ReadNpy(test::Reference("dinov2_tiny_input.npy"));
  const DinoV2Impl::Features f = vit->forward_features(x);
  const at::Tensor ref_p = io::ReadNpy(test::Reference("dinov2_tiny_patchtokens.npy"));
  const at::Tensor ref_c = io::ReadNpy(test::Reference("dinov2_tiny_clstoken.npy"));
  ASSERT_EQ(f.patch_tokens.sizes(), ref_p.sizes());
  const double ep = test::MaxAbsDiff(f.patch_tokens, ref_p), ec = test::MaxAbsDiff(f.cls_token, ref_c);
  std::cout << "[parity] DINOv2 tiny: patch tokens max abs error " << ep << ", cls token " << ec << "\n";
  EXPECT_GT(ref_p.abs().max().item<double>(), 0.1);  // not a vacuous comparison
  EXPECT_LE(ep, 1e-4);
  EXPECT_LE(ec, 1e-4);
  EXPECT_EQ(vit->FeatureMap(x).sizes(), (std::vector<int64_t>{1, 64, 16, 20}));
  // Sides that are not multiples of 14 are refused, never cropped.
  EXPECT_THROW(vit->forward_features(at::zeros({1, 3, 225, 280})), std::invalid_argument);
}

TEST(DinoV2, VitLShapesLoadAndCount304M) {
  // A state_dict with ViT-L/14 shapes (random values), built here.
  DinoV2 ref(DinoV2Config::VitL14());
  io::StateDict sd;
  sd.source = "vitl14-shapes";
  for (const auto& p : ref->named_parameters(true)) sd.entries.emplace_back(p.key(), p.value());
  const DinoV2Config c = DinoV2ConfigFromStateDict(sd);
  EXPECT_EQ(c.embed_dim, 1024);
  EXPECT_EQ(c.depth, 24);
  EXPECT_EQ(c.num_heads, 16);
  DinoV2 vit = LoadDinoV2(sd);
  const int64_t n = vit->NumParameters();
  std::cout << "[dinov2] ViT-L/14 parameters: " << n << "\n";
  EXPECT_EQ(n / 1000000, 304);
}

TEST(DinoV2, SwiGluVariantForViTg) {
  // ViT-g/14's FFN is SwiGLU (mlp.w12 / mlp.w3): shapes recognised, forward runs.
  DinoV2Config c{128, 2, 4, 4.0, 14, 70, true};
  DinoV2 m(c);
  io::StateDict sd;
  sd.source = "swiglu";
  for (const auto& p : m->named_parameters(true)) sd.entries.emplace_back(p.key(), p.value());
  EXPECT_TRUE(sd.Contains("blocks.1.mlp.w12.weight"));
  EXPECT_EQ(sd.Find("blocks.0.mlp.w3.weight")->size(1), (int(128 * 4 * 2 / 3) + 7) / 8 * 8);
  DinoV2 l = LoadDinoV2(sd, 4);
  EXPECT_TRUE(l->config().swiglu);
  c10::InferenceMode guard;
  EXPECT_EQ(l->FeatureMap(at::randn({1, 3, 28, 42})).sizes(), (std::vector<int64_t>{1, 128, 2, 3}));
  EXPECT_EQ(DinoV2Config::VitG14().FfnHidden(), 4096);
}

}  // namespace
}  // namespace dedode::models

namespace dedode::models {
namespace {

// The blocked CPU attention equals softmax(q k^T) v on the whole score tensor, in fp32
// (one head per block) and in bf16 with blocks that do not divide the token count.
TEST(DinoV2, BlockedAttentionEqualsTheWholeScoreTensor) {
  at::manual_seed(3);
  struct RestoreRows {
    ~RestoreRows() { SetAttentionBlockRows(256); }
  } restore;
  // Strided views, as DinoBlock passes them (slices of the permuted qkv projection).
  const at::Tensor qkv = at::randn({2, 37, 3, 3, 8}).permute({2, 0, 3, 1, 4});
  const at::Tensor q = qkv[0] * 0.5, k = qkv[1], v = qkv[2];
  ASSERT_FALSE(k.is_contiguous());
  auto reference = [](const at::Tensor& q, const at::Tensor& k, const at::Tensor& v) {
    return at::matmul(at::matmul(q, k.transpose(-2, -1)).softmax(-1), v).transpose(1, 2).reshape({2, 37, 24});
  };
  const at::Tensor ref = reference(q.to(at::kDouble), k.to(at::kDouble), v.to(at::kDouble)).to(at::kFloat);
  EXPECT_LT((BlockedAttention(q, k, v) - ref).abs().max().item<double>(), 1e-5);
  for (int64_t rows : {1, 5, 36, 37, 256}) {
    SCOPED_TRACE(rows);
    SetAttentionBlockRows(rows);
    const at::Tensor b = BlockedAttention(q.to(at::kBFloat16), k.to(at::kBFloat16), v.to(at::kBFloat16));
    const at::Tensor whole = reference(q.to(at::kBFloat16), k.to(at::kBFloat16), v.to(at::kBFloat16));
    EXPECT_EQ(b.sizes(), (std::vector<int64_t>{2, 37, 24}));
    EXPECT_LT((b.to(at::kFloat) - whole.to(at::kFloat)).abs().max().item<double>(), 0.05);  // bf16 rounding
    EXPECT_LT((b.to(at::kFloat) - ref).abs().max().item<double>(), 0.05);
  }
  SetAttentionBlockRows(256);
  EXPECT_THROW(SetAttentionBlockRows(0), std::invalid_argument);
  EXPECT_THROW(BlockedAttention(q, k, v.narrow(2, 0, 5)), std::invalid_argument);
}

}  // namespace
}  // namespace dedode::models
