#include "dedode/models/dinov2.h"

#include <ATen/ATen.h>

#include <cmath>
#include <algorithm>
#include <atomic>
#include <stdexcept>

#include "dedode/kernels/matmul.h"
#include "dedode/models/state_dict.h"

namespace dedode::models {
namespace {

namespace nn = torch::nn;

// "blocks.<i>.<name>" -> registered as submodule "blocks" (ModuleList) -> "<i>" -> name.
// The official nesting is blocks.<i>.attn.qkv / mlp.fc1 / ls1.gamma: mirror it with
// holder modules so the state_dict names match.
class Holder : public nn::Module {};

}  // namespace

int DinoV2Config::FfnHidden() const {
  const int h = int(embed_dim * mlp_ratio);
  return swiglu ? (int(h * 2 / 3) + 7) / 8 * 8 : h;
}

DinoBlockImpl::DinoBlockImpl(int dim, int heads, int hidden, bool swiglu) : heads_(heads) {
  if (dim % heads != 0) throw std::invalid_argument("DINOv2: embed_dim must be divisible by num_heads");
  norm1 = register_module("norm1", nn::LayerNorm(nn::LayerNormOptions({dim}).eps(1e-6)));
  auto attn = register_module("attn", std::make_shared<Holder>());
  qkv = attn->register_module("qkv", nn::Linear(dim, 3 * dim));
  proj = attn->register_module("proj", nn::Linear(dim, dim));
  auto ls1 = register_module("ls1", std::make_shared<Holder>());
  gamma1 = ls1->register_parameter("gamma", at::ones({dim}));
  norm2 = register_module("norm2", nn::LayerNorm(nn::LayerNormOptions({dim}).eps(1e-6)));
  auto mlp = register_module("mlp", std::make_shared<Holder>());
  if (swiglu) {
    w12 = mlp->register_module("w12", nn::Linear(dim, 2 * hidden));
    w3 = mlp->register_module("w3", nn::Linear(hidden, dim));
  } else {
    fc1 = mlp->register_module("fc1", nn::Linear(dim, hidden));
    fc2 = mlp->register_module("fc2", nn::Linear(hidden, dim));
  }
  auto ls2 = register_module("ls2", std::make_shared<Holder>());
  gamma2 = ls2->register_parameter("gamma", at::ones({dim}));
}

namespace {

// y = x W^T + b through kernels::MatMulNT (oneDNN GEMM on CPU for float32: ~5x faster
// than Debian's OpenBLAS here; bf16/fp16 and CUDA go to at::linear).
at::Tensor Linear(const at::Tensor& x, const nn::Linear& l) {
  if (!x.device().is_cpu() || x.scalar_type() != at::kFloat) return at::linear(x, l->weight, l->bias);
  const auto sizes = x.sizes().vec();
  at::Tensor y = kernels::MatMulNT(x.reshape({-1, sizes.back()}), l->weight).add_(l->bias);
  std::vector<int64_t> out(sizes.begin(), sizes.end() - 1);
  out.push_back(l->weight.size(0));
  return y.view(out);
}

// softmax(q k^T) v per (batch, head) on the CPU, in blocks of query rows: one head's
// scores at a time (bf16: a block of rows, which stays in cache) instead of a (heads, N, N)
// tensor in memory (630 MB per layer at 3137 tokens, written and read three times by the
// softmax). Rows are independent, so the result is the official one up to the GEMMs'
// summation order. q is already scaled;
// q, k, v: (B, H, N, d); returns (B, N, H * d), the layout the output projection reads.
std::atomic<int64_t> g_attention_rows{256};  // rows per block (tests and benchmarks change it)

at::Tensor BlockedAttentionImpl(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v) {
  const int64_t B = q.size(0), H = q.size(1), N = q.size(2), d = q.size(3);
  const bool fp32 = q.scalar_type() == at::kFloat;
  // fp32 runs through MatMulNT (oneDNN), which reorders its second operand on every call:
  // there a whole head per call is fastest (dedode_dinov2_bench, 2 threads: one ViT-L
  // block took ~420 ms with whole heads, 1144 ms with 256-row blocks). bf16 goes to
  // at::matmul, where 256-row blocks were the fastest of 64 / 128 / 256 / 512 / whole
  // (289 ms against 328 whole, in one sweep).
  const int64_t rows = fp32 ? N : g_attention_rows.load(std::memory_order_relaxed);
  at::Tensor out = at::empty({B, N, H, d}, q.options());
  for (int64_t b = 0; b < B; ++b) {
    for (int64_t h = 0; h < H; ++h) {
      const at::Tensor qh = q[b][h], kh = k[b][h].contiguous();
      const at::Tensor vt = fp32 ? v[b][h].t().contiguous() : v[b][h].contiguous();  // fp32: (d, N); else (N, d)
      for (int64_t r0 = 0; r0 < N; r0 += rows) {
        const int64_t r = std::min(rows, N - r0);
        const at::Tensor qc = qh.narrow(0, r0, r).contiguous();
        const at::Tensor p = (fp32 ? kernels::MatMulNT(qc, kh) : at::matmul(qc, kh.t())).softmax(-1);
        out[b].narrow(0, r0, r).select(1, h).copy_(fp32 ? kernels::MatMulNT(p, vt) : at::matmul(p, vt));
      }
    }
  }
  return out.view({B, N, H * d});
}

}  // namespace

at::Tensor BlockedAttention(const at::Tensor& q, const at::Tensor& k, const at::Tensor& v) {
  if (q.dim() != 4 || k.sizes() != q.sizes() || v.sizes() != q.sizes() || !q.device().is_cpu())
    throw std::invalid_argument("BlockedAttention: q, k, v must be CPU tensors of one (B, H, N, d) shape");
  return BlockedAttentionImpl(q, k, v);
}

void SetAttentionBlockRows(int64_t rows) {
  if (rows < 1) throw std::invalid_argument("SetAttentionBlockRows: rows must be >= 1");
  g_attention_rows.store(rows, std::memory_order_relaxed);
}

at::Tensor DinoBlockImpl::forward(const at::Tensor& x) {
  const int64_t B = x.size(0), N = x.size(1), C = x.size(2);
  // Attention (official Attention.forward).
  const at::Tensor qkv_out =
      Linear(norm1->forward(x), qkv).reshape({B, N, 3, heads_, C / heads_}).permute({2, 0, 3, 1, 4});
  const at::Tensor q = qkv_out[0] * std::pow(double(C / heads_), -0.5), k = qkv_out[1], v = qkv_out[2];
  at::Tensor a;
  if (x.device().is_cpu()) {
    a = Linear(BlockedAttentionImpl(q, k, v), proj);
  } else {
    const at::Tensor attn = at::matmul(q, k.transpose(-2, -1)).softmax(-1);
    a = Linear(at::matmul(attn, v).transpose(1, 2).reshape({B, N, C}), proj);
  }
  at::Tensor y = x + a * gamma1;
  at::Tensor m;
  if (w12) {  // SwiGLU: silu(x1) * x2 with (x1, x2) = chunks of w12(x)
    const at::Tensor x12 = Linear(norm2->forward(y), w12);
    const auto parts = x12.chunk(2, -1);
    m = Linear(at::silu(parts[0]) * parts[1], w3);
  } else {
    m = Linear(at::gelu(Linear(norm2->forward(y), fc1)), fc2);
  }
  return y + m * gamma2;
}

DinoV2Impl::DinoV2Impl(const DinoV2Config& c) : config_(c) {
  if (c.embed_dim <= 0 || c.depth <= 0 || c.num_heads <= 0 || c.patch_size <= 0 || c.img_size < c.patch_size)
    throw std::invalid_argument("DINOv2: invalid configuration");
  const int grid = c.img_size / c.patch_size;
  cls_token = register_parameter("cls_token", at::zeros({1, 1, c.embed_dim}));
  pos_embed = register_parameter("pos_embed", at::zeros({1, 1 + grid * grid, c.embed_dim}));
  mask_token = register_parameter("mask_token", at::zeros({1, c.embed_dim}));
  auto pe = register_module("patch_embed", std::make_shared<Holder>());
  patch_proj =
      pe->register_module("proj", nn::Conv2d(nn::Conv2dOptions(3, c.embed_dim, c.patch_size).stride(c.patch_size)));
  blocks = nn::ModuleList();
  const int hidden = c.FfnHidden();
  for (int i = 0; i < c.depth; ++i) {
    block_list_.emplace_back(c.embed_dim, c.num_heads, hidden, c.swiglu);
    blocks->push_back(block_list_.back());
  }
  register_module("blocks", blocks);
  norm = register_module("norm", nn::LayerNorm(nn::LayerNormOptions({c.embed_dim}).eps(1e-6)));
}

at::Tensor DinoV2Impl::InterpolatePosEncoding(int64_t gh, int64_t gw) const {
  const int64_t N = pos_embed.size(1) - 1;
  const int64_t n = int64_t(std::lround(std::sqrt(double(N))));
  if (n * n != N) throw std::runtime_error("DINOv2: position embedding is not a square grid");
  if (gh == n && gw == n) return pos_embed;
  const int64_t D = pos_embed.size(2);
  const at::Tensor pe = pos_embed.to(at::kFloat);
  const at::Tensor patch = pe.narrow(1, 1, N).reshape({1, n, n, D}).permute({0, 3, 1, 2});
  // scale_factor = (g + 0.1) / n: output size floor(n * s) = g, source coordinates via 1/s.
  const double sh = (double(gh) + 0.1) / double(n), sw = (double(gw) + 0.1) / double(n);
  const at::Tensor up = at::upsample_bicubic2d(patch, {gh, gw}, false, sh, sw);
  return at::cat({pe.narrow(1, 0, 1), up.permute({0, 2, 3, 1}).reshape({1, gh * gw, D})}, 1)
      .to(pos_embed.scalar_type());
}

DinoV2Impl::Features DinoV2Impl::forward_features(const at::Tensor& x_in) {
  if (x_in.dim() != 4 || x_in.size(1) != 3)
    throw std::invalid_argument("DINOv2: expected images of shape (B, 3, H, W), got " + ShapeString(x_in.sizes()));
  const int64_t H = x_in.size(2), W = x_in.size(3), p = config_.patch_size;
  if (H % p || W % p || H < p || W < p)
    throw std::invalid_argument("DINOv2: image sides must be positive multiples of " + std::to_string(p) + ", got " +
                                std::to_string(W) + "x" + std::to_string(H) + " (pad or resize; nothing is cropped)");
  const at::Tensor x = x_in.to(cls_token.scalar_type());
  at::Tensor t = patch_proj->forward(x).flatten(2).transpose(1, 2);  // (B, gh*gw, D)
  t = at::cat({cls_token.expand({t.size(0), -1, -1}), t}, 1);
  t = t + InterpolatePosEncoding(H / p, W / p);
  for (auto& b : block_list_) t = b->forward(t);
  const at::Tensor xn = norm->forward(t);
  return {xn.select(1, 0), xn.narrow(1, 1, xn.size(1) - 1)};
}

at::Tensor DinoV2Impl::FeatureMap(const at::Tensor& x) {
  const Features f = forward_features(x);
  const int64_t p = config_.patch_size;
  return f.patch_tokens.permute({0, 2, 1}).reshape({x.size(0), config_.embed_dim, x.size(2) / p, x.size(3) / p});
}

int64_t DinoV2Impl::NumParameters() const {
  int64_t n = 0;
  for (const auto& t : parameters()) n += t.numel();
  return n;
}

DinoV2Config DinoV2ConfigFromStateDict(const io::StateDict& sd, int num_heads) {
  auto need = [&](const std::string& k) -> const at::Tensor& {
    const at::Tensor* t = sd.Find(k);
    if (!t) throw std::runtime_error(sd.source + ": missing key '" + k + "' (not a DINOv2 checkpoint?)");
    return *t;
  };
  DinoV2Config c;
  const at::Tensor& pw = need("patch_embed.proj.weight");
  if (pw.dim() != 4 || pw.size(1) != 3 || pw.size(2) != pw.size(3))
    throw std::runtime_error(sd.source + ": patch_embed.proj.weight has shape " + ShapeString(pw.sizes()));
  c.embed_dim = int(pw.size(0));
  c.patch_size = int(pw.size(2));
  const at::Tensor& pos = need("pos_embed");
  const int64_t grid = int64_t(std::lround(std::sqrt(double(pos.size(1) - 1))));
  c.img_size = int(grid * c.patch_size);
  c.depth = 0;
  while (sd.Contains("blocks." + std::to_string(c.depth) + ".norm1.weight")) ++c.depth;
  if (c.depth == 0) throw std::runtime_error(sd.source + ": no transformer blocks ('blocks.<i>.*')");
  c.swiglu = sd.Contains("blocks.0.mlp.w12.weight");
  if (c.swiglu) {
    // Official ViT-g: mlp_ratio 4 with the 2/3 SwiGLU width; check the stored width fits.
    c.mlp_ratio = 4.0;
    if (need("blocks.0.mlp.w3.weight").size(1) != c.FfnHidden())
      throw std::runtime_error(sd.source + ": SwiGLU hidden width " +
                               std::to_string(need("blocks.0.mlp.w3.weight").size(1)) + " is not the official " +
                               std::to_string(c.FfnHidden()));
  } else {
    c.mlp_ratio = double(need("blocks.0.mlp.fc1.weight").size(0)) / c.embed_dim;
  }
  if (num_heads > 0)
    c.num_heads = num_heads;
  else if (c.embed_dim == 384)
    c.num_heads = 6;
  else if (c.embed_dim == 768)
    c.num_heads = 12;
  else if (c.embed_dim == 1024)
    c.num_heads = 16;
  else if (c.embed_dim == 1536)
    c.num_heads = 24;
  else
    throw std::runtime_error(sd.source + ": embed_dim " + std::to_string(c.embed_dim) +
                             " is not an official DINOv2 variant; give num_heads explicitly");
  return c;
}

DinoV2 LoadDinoV2(const io::StateDict& sd, int num_heads) {
  DinoV2 m(DinoV2ConfigFromStateDict(sd, num_heads));
  LoadStateDictStrict(*m, sd, "a DINOv2 ViT");
  m->eval();
  return m;
}

DinoV2 LoadDinoV2(const std::string& path, int num_heads) { return LoadDinoV2(io::LoadStateDict(path), num_heads); }

}  // namespace dedode::models
