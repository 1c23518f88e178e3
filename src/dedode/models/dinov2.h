// DINOv2 vision transformer (Oquab et al. 2023; official DinoVisionTransformer as
// vendored in DeDoDe/transformer/dinov2.py), inference only. Registered names equal the
// official state_dict keys (dinov2_vitl14_pretrain.pth): cls_token, pos_embed,
// mask_token, patch_embed.proj.*, blocks.<i>.{norm1,attn.qkv,attn.proj,ls1.gamma,norm2,
// mlp.fc1,mlp.fc2,ls2.gamma}.*, norm.*. Pre-norm blocks with LayerScale, MLP FFN, GELU,
// LayerNorm eps 1e-6; the 37x37 position embedding (img_size 518) is resized to the
// input's patch grid exactly as interpolate_pos_encoding does: bicubic with
// scale_factor = (grid + 0.1) / 37, i.e. source coordinates use that scale, not the size ratio.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include <string>
#include <vector>

#include "dedode/io/checkpoint.h"

namespace dedode::models {

struct DinoV2Config {
  int embed_dim = 1024;    // ViT-L
  int depth = 24;          // blocks
  int num_heads = 16;      // attention heads
  double mlp_ratio = 4.0;  // hidden = embed_dim * mlp_ratio
  int patch_size = 14;     // patch side in pixels
  int img_size = 518;      // training size: pos_embed holds (img_size / patch)^2 + 1 entries
  bool swiglu = false;     // FFN: false = MLP (fc1, GELU, fc2); true = SwiGLU (w12, w3), ViT-g

  static DinoV2Config VitS14() { return {384, 12, 6, 4.0, 14, 518, false}; }
  static DinoV2Config VitB14() { return {768, 12, 12, 4.0, 14, 518, false}; }
  static DinoV2Config VitL14() { return {1024, 24, 16, 4.0, 14, 518, false}; }
  static DinoV2Config VitG14() { return {1536, 40, 24, 4.0, 14, 518, true}; }  // official ffn 'swiglufused'
  // Hidden width of the FFN (SwiGLU: 2/3 of mlp_ratio * dim, rounded up to a multiple of 8).
  int FfnHidden() const;
};

// Dimensions read from a checkpoint's shapes (embed_dim, depth, mlp hidden, patch, grid);
// num_heads is not stored in the weights: it is taken from the official variants by
// embed_dim (384: 6, 768: 12, 1024: 16, 1536: 24) unless `num_heads` > 0.
DinoV2Config DinoV2ConfigFromStateDict(const io::StateDict& sd, int num_heads = 0);

// Query rows per block of the CPU bf16 / fp16 attention (default 256; fp32 takes a whole
// head per block; DinoBlockImpl::forward). A forward running meanwhile may use either
// value. For tests and benchmarks.
void SetAttentionBlockRows(int64_t rows);

// The CPU attention core of DinoBlockImpl::forward: softmax(q k^T) v per batch and head,
// one block of query rows at a time. q (already scaled), k, v: (B, H, N, d) on the CPU;
// returns (B, N, H * d). Exposed for tests and benchmarks.
at::Tensor BlockedAttention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v);

class DinoBlockImpl : public torch::nn::Module {
 public:
  DinoBlockImpl(int dim, int heads, int hidden, bool swiglu);
  at::Tensor forward(const at::Tensor& x);
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr};
  torch::nn::Linear qkv{nullptr}, proj{nullptr};
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};  // MLP FFN ("mlp.fc1", "mlp.fc2")
  torch::nn::Linear w12{nullptr}, w3{nullptr};   // SwiGLU FFN ("mlp.w12", "mlp.w3")
  at::Tensor gamma1, gamma2;                     // LayerScale

 private:
  int heads_;
};
TORCH_MODULE(DinoBlock);

class DinoV2Impl : public torch::nn::Module {
 public:
  explicit DinoV2Impl(const DinoV2Config& config = DinoV2Config::VitL14());
  struct Features {
    at::Tensor cls_token;     // (B, D) x_norm_clstoken
    at::Tensor patch_tokens;  // (B, H/14 * W/14, D) x_norm_patchtokens, row-major patches
  };
  // x: (B, 3, H, W) with H, W multiples of the patch size.
  Features forward_features(const at::Tensor& x);
  // Patch tokens as a feature map (B, D, H/14, W/14) (what DeDoDe-G's FrozenDINOv2 returns).
  at::Tensor FeatureMap(const at::Tensor& x);
  // Position embedding for a gh x gw patch grid: (1, 1 + gh*gw, D).
  at::Tensor InterpolatePosEncoding(int64_t gh, int64_t gw) const;
  const DinoV2Config& config() const { return config_; }
  int64_t NumParameters() const;

  at::Tensor cls_token, pos_embed, mask_token;
  torch::nn::Conv2d patch_proj{nullptr};
  torch::nn::ModuleList blocks{nullptr};
  torch::nn::LayerNorm norm{nullptr};

 private:
  DinoV2Config config_;
  std::vector<DinoBlock> block_list_;
};
TORCH_MODULE(DinoV2);

// Builds from a checkpoint (strict keys), eval mode, optionally stored in bf16/fp16.
DinoV2 LoadDinoV2(const std::string& path, int num_heads = 0);
DinoV2 LoadDinoV2(const io::StateDict& sd, int num_heads = 0);

}  // namespace dedode::models
