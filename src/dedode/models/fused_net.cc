#include "dedode/models/fused_net.h"

#include <ATen/ATen.h>
#include <c10/core/InferenceMode.h>
#include <torch/nn/modules/batchnorm.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/pooling.h>

#include <algorithm>
#include <chrono>
#include <stdexcept>

#include "dedode/kernels/bilinear_taps.h"
#include "dedode/kernels/depthwise.h"
#include "dedode/util/process_stats.h"

namespace dedode::models {
namespace {

using util::Clock;
const auto Ms = util::MsSince;

}  // namespace

EncoderConv ResolveEncoderConv(Precision /*precision*/, EncoderConv e, const c10::Device& dev) {
  if (e != EncoderConv::kAuto) return e;
  // On the CPU the VGG's 3x3 convolutions run through oneDNN's fp32 Winograd kernels where
  // it has them (AVX-512), under every precision: fp32 arithmetic as exact as the direct
  // convolutions against the official outputs (max logit error 1.0e-4 vs 9.5e-5 direct,
  // FusedNet.WinogradEncoderKeepsFp32Parity), the encoder about 2x faster, for ~430 MB
  // more peak RSS (transformed weights, scratchpad: 1537 vs 1110 MiB in `dedode bench`).
  // Under reduced precision it also keeps the early layers, which amplify bf16 rounding (one
  // layer in bf16 costs up to 4% of the top keypoints, docs/BENCHMARKS.md), in fp32.
  // `direct` keeps ATen's convolutions.
  const bool winograd = dev.is_cpu() && kernels::OneDnnAvailable() && kernels::OneDnnHasWinograd();
  return winograd ? EncoderConv::kWinograd : EncoderConv::kDirect;
}

FusedNet FusedNet::Build(VGG19Impl& vgg, DecoderImpl& decoder, UpsampleMode mode, Precision p, const c10::Device& dev,
                         EncoderConv encoder) {
  if (p == Precision::kFloat16 && !dev.is_cuda())
    throw std::invalid_argument("fp16 inference is supported on CUDA only; use bf16 or fp32 on CPU");
  if (p == Precision::kBFloat16 && dev.is_cpu() && !at::hasMKLDNN())
    throw std::invalid_argument("bf16 on CPU needs a libtorch built with oneDNN (mkldnn)");
  if (encoder == EncoderConv::kWinograd) {
    if (!dev.is_cpu())
      throw std::invalid_argument("the Winograd encoder runs on the CPU through oneDNN; on " + dev.str() +
                                  " use encoder convolution auto or direct (cuDNN picks its algorithms)");
    if (!kernels::OneDnnAvailable())
      throw std::invalid_argument(
          "the Winograd encoder needs dedode built with oneDNN (libdnnl-dev, -DDEDODE_WITH_ONEDNN=ON)");
    if (!kernels::OneDnnHasWinograd())
      throw std::invalid_argument("the Winograd encoder: oneDNN has no Winograd kernel for this CPU (needs AVX-512)");
  }
  const bool winograd = ResolveEncoderConv(p, encoder, dev) == EncoderConv::kWinograd;
  c10::InferenceMode guard;
  FusedNet f;
  f.mode_ = mode;
  f.precision_ = p;
  f.device_ = dev;
  f.num_prototypes_ = decoder.num_prototypes();
  at::ScalarType dt = PrecisionDtype(p);
  // On CPU the decoder (depthwise 5x5 + small 1x1 convolutions, memory bound) gains from
  // bf16 only with the AVX-512 depthwise kernel; without it, it stays fp32 (faster there).
  const at::ScalarType decoder_dt =
      (p == Precision::kBFloat16 && dev.is_cpu() && !kernels::DepthwiseHasFastBf16()) ? at::kFloat : dt;
  f.decoder_dtype_ = decoder_dt;
  // conv -> BN folding: w' = w * s, b' = (b - mean) * s + beta, s = gamma / sqrt(var + eps);
  // `scale` multiplies the conv's input (the residual's 1/1.4 folded into out_conv); `to`
  // is the weights' compute dtype.
  auto fold = [&](torch::nn::Conv2dImpl& conv, torch::nn::BatchNorm2dImpl* bn, double scale, bool depthwise,
                  at::ScalarType to) {
    at::Tensor w = conv.weight.detach().to(at::kDouble);
    at::Tensor b = conv.bias.defined() ? conv.bias.detach().to(at::kDouble) : at::zeros({w.size(0)}, at::kDouble);
    if (bn) {
      const at::Tensor s =
          bn->weight.detach().to(at::kDouble) / (bn->running_var.detach().to(at::kDouble) + bn->options.eps()).sqrt();
      w = w * s.view({-1, 1, 1, 1});
      b = (b - bn->running_mean.detach().to(at::kDouble)) * s + bn->bias.detach().to(at::kDouble);
    }
    w = w * scale;  // out_conv(x * scale) = (W * scale) x + b: the bias is not scaled
    Conv c;
    c.kernel = int(w.size(-1));
    c.groups = int(conv.options.groups());
    // Depthwise weights stay float32 for the CPU kernel (which accumulates in fp32).
    const bool own_kernel = depthwise && dev.is_cpu();
    const at::ScalarType wdt = own_kernel ? at::kFloat : to;
    c.weight = w.to(dev, wdt).contiguous(at::MemoryFormat::ChannelsLast);
    c.bias = b.to(dev, wdt);
    return c;
  };
  // VGG: layers are conv, bn, relu (x16) with max-pools in between.
  auto& layers = vgg.layers;
  int convs = 0;
  for (size_t i = 0; i < layers->size(); ++i) {
    if (auto* conv = layers[i]->as<torch::nn::Conv2dImpl>()) {
      auto* bn = layers[i + 1]->as<torch::nn::BatchNorm2dImpl>();
      if (!bn) throw std::logic_error("VGG layout: conv without BN");
      // Reduced precision keeps the first conv (3 -> 64, 0.3% of the FLOPs) in fp32 on the
      // fp32 image: rounding the normalised image itself to bf16 (8-bit mantissa, about one
      // grey level) cost 2% of the top-10k keypoints (measured, docs/BENCHMARKS.md).
      const bool fp32_here = winograd || (convs == 0 && dt != at::kFloat);
      if (fp32_here && !winograd) f.first_conv_fp32_ = true;
      f.vgg_.push_back(fold(*conv, bn, 1.0, false, fp32_here ? at::kFloat : dt));
      ++convs;
    } else if (layers[i]->as<torch::nn::MaxPool2dImpl>()) {
      f.pool_after_.push_back(convs - 1);
    }
  }
  if (winograd) {
    std::vector<kernels::OneDnnVggLayer> chain;
    for (size_t i = 0; i < f.vgg_.size(); ++i) {
      Conv& c = f.vgg_[i];
      c.weight = c.weight.contiguous();  // OIHW, shared with the chain (its plans hold the reordered copies)
      const bool pooled = std::find(f.pool_after_.begin(), f.pool_after_.end(), int(i)) != f.pool_after_.end();
      chain.push_back({c.weight, c.bias, pooled});
    }
    kernels::OneDnnVggOptions o;
    o.winograd = true;
    o.feature_dtype = decoder_dt;
    f.winograd_ = kernels::OneDnnVgg(std::move(chain), o);
  }
  // Decoder levels.
  dt = decoder_dt;
  for (size_t li = 0; li < decoder.num_levels(); ++li) {
    const DecoderLevel& dl = decoder.levels()[li];
    auto& r = *decoder.layers[dl.scale]->as<ConvRefinerImpl>();
    Level L;
    L.scale = dl.scale;
    L.residual = dl.refiner.residual;
    auto block = [&](torch::nn::Module& seq, bool depthwise) {
      auto children = seq.children();
      auto* c1 = children.at(0)->as<torch::nn::Conv2dImpl>();
      auto* bn = children.at(1)->as<torch::nn::BatchNorm2dImpl>();
      auto* c2 = children.at(3)->as<torch::nn::Conv2dImpl>();
      return std::make_pair(fold(*c1, bn, 1.0, depthwise, dt), fold(*c2, nullptr, 1.0, false, dt));
    };
    Conv block1_a;
    std::tie(block1_a, L.block1_b) = block(*r.block1, false);
    // block1's first 1x1 conv over cat(features, context) = W_f features + W_c context:
    // split so the concatenation is never built.
    const int64_t ctx = li == 0 ? 0 : decoder.levels()[li - 1].refiner.out_dim - f.num_prototypes_;
    const int64_t feat = block1_a.weight.size(1) - ctx;
    if (feat <= 0) throw std::logic_error("decoder level " + dl.scale + ": context wider than block1's input");
    L.block1_feat = {block1_a.weight.narrow(1, 0, feat).contiguous(at::MemoryFormat::ChannelsLast), block1_a.bias, 1,
                     1};
    if (ctx > 0)
      L.block1_ctx = {block1_a.weight.narrow(1, feat, ctx).contiguous(at::MemoryFormat::ChannelsLast), at::Tensor(), 1,
                      1};
    for (const auto& hb : r.hidden_blocks->children()) L.hidden.push_back(block(*hb, true));
    const Conv out = fold(*r.out_conv, nullptr, L.residual ? 1.0 / 1.4 : 1.0, false, dt);
    const int64_t P = f.num_prototypes_, total = out.weight.size(0);
    L.out_proto = {out.weight.narrow(0, 0, P).contiguous(at::MemoryFormat::ChannelsLast),
                   out.bias.narrow(0, 0, P).contiguous(), 1, 1};
    L.out_context = {out.weight.narrow(0, P, total - P).contiguous(at::MemoryFormat::ChannelsLast),
                     out.bias.narrow(0, P, total - P).contiguous(), 1, 1};
    f.levels_.push_back(std::move(L));
  }
  // Compose each level's context rows of out_conv with the next level's block1_ctx (in
  // double, from the unrounded folded weights) where the composed map is no wider than the
  // context it replaces (then the upsampling moves no more channels than before).
  for (size_t li = 0; li + 1 < f.levels_.size(); ++li) {
    auto& cur = *decoder.layers[decoder.levels()[li].scale]->as<ConvRefinerImpl>();
    auto& next = *decoder.layers[decoder.levels()[li + 1].scale]->as<ConvRefinerImpl>();
    Level& L = f.levels_[li];
    const Level& N = f.levels_[li + 1];
    if (!N.block1_ctx.weight.defined()) continue;
    const int64_t P = f.num_prototypes_, ctx = N.block1_ctx.weight.size(1), hidden_next = N.block1_ctx.weight.size(0);
    if (hidden_next > ctx) continue;
    const Conv out = fold(*cur.out_conv, nullptr, L.residual ? 1.0 / 1.4 : 1.0, false, at::kDouble);
    auto next_children = next.block1->children();
    const Conv b1 = fold(*next_children.at(0)->as<torch::nn::Conv2dImpl>(),
                         next_children.at(1)->as<torch::nn::BatchNorm2dImpl>(), 1.0, false, at::kDouble);
    const int64_t feat = b1.weight.size(1) - ctx;
    const at::Tensor wo = out.weight.narrow(0, P, ctx).reshape({ctx, -1}), bo = out.bias.narrow(0, P, ctx);
    const at::Tensor wc = b1.weight.narrow(1, feat, ctx).reshape({hidden_next, ctx});
    const at::Tensor w = at::matmul(wc, wo), b = at::matmul(wc, bo);
    L.context_next = {w.view({hidden_next, w.size(1), 1, 1}).to(dev, dt).contiguous(at::MemoryFormat::ChannelsLast),
                      b.to(dev, dt).contiguous(), 1, 1};
    L.context_folded = true;
  }
  return f;
}

FusedNet FusedNet::FromDetector(DeDoDeDetectorImpl& d, Precision p, const c10::Device& dev, EncoderConv e) {
  return Build(*d.encoder, *d.decoder, UpsampleMode::kBicubic, p, dev, e);
}

FusedNet FusedNet::FromDescriptor(DeDoDeDescriptorImpl& d, Precision p, const c10::Device& dev, EncoderConv e) {
  FusedNet f = Build(*d.vgg, *d.decoder, UpsampleMode::kBilinear, p, dev, e);
  if (d.is_g()) {
    if (!d.dinov2()) throw std::logic_error("descriptor G without DINOv2");
    f.dino_ = d.dinov2();
    f.dino_->to(dev);
  }
  return f;
}

at::Tensor FusedNet::RunConv(const at::Tensor& x, const Conv& c, bool relu) const {
  if (c.groups > 1 && x.device().is_cpu())  // oneDNN may hand back NCHW for small maps: normalise
    return kernels::DepthwiseConvNhwc(x.contiguous(at::MemoryFormat::ChannelsLast), c.weight, c.bias, relu);
  at::Tensor y = at::conv2d(x, c.weight, c.bias, 1, c.kernel / 2, 1, c.groups);
  return relu ? y.relu_() : y;
}

std::vector<at::Tensor> FusedNet::Encode(const at::Tensor& input) const {
  if (winograd_.defined()) return winograd_.Run(input);
  std::vector<at::Tensor> feats;
  at::Tensor x = input;
  size_t pool = 0;
  for (size_t i = 0; i < vgg_.size(); ++i) {
    x = RunConv(x, vgg_[i], true);
    if (i == 0 && first_conv_fp32_)  // fp32 image in, compute dtype out
      x = x.to(PrecisionDtype(precision_)).contiguous(at::MemoryFormat::ChannelsLast);
    if (pool < pool_after_.size() && pool_after_[pool] == int(i)) {
      feats.push_back(x);
      ++pool;
      if (feats.size() < pool_after_.size()) x = at::max_pool2d(x, {2, 2}, {2, 2});
    }
  }
  return feats;
}

at::Tensor FusedNet::Forward(const at::Tensor& images, StageTimes* times) const { return Run(images, nullptr, times); }

at::Tensor FusedNet::Describe(const at::Tensor& images, const at::Tensor& keypoints, StageTimes* times) const {
  if (mode_ != UpsampleMode::kBilinear)
    throw std::logic_error("FusedNet::Describe is for descriptors (bilinear decoders); use Forward");
  if (keypoints.dim() != 3 || keypoints.size(2) != 2 || keypoints.size(0) != images.size(0))
    throw std::invalid_argument("FusedNet::Describe: keypoints must be (B, K, 2) with the images' B = " +
                                std::to_string(images.size(0)));
  return Run(images, &keypoints, times);
}

at::Tensor FusedNet::Run(const at::Tensor& images, const at::Tensor* keypoints, StageTimes* times) const {
  if (!defined()) throw std::logic_error("FusedNet: empty engine");
  CheckImageBatch(images, "FusedNet");
  c10::InferenceMode guard;
  const at::ScalarType dt = PrecisionDtype(precision_);
  auto t0 = Clock::now();
  const at::ScalarType input_dt = first_conv_fp32_ || winograd_.defined() ? at::kFloat : dt;
  // The oneDNN chain reads NCHW (it reorders into its own layout); ATen convs take NHWC.
  const at::Tensor input = images.to(device_, input_dt);
  std::vector<at::Tensor> feats =
      Encode(winograd_.defined() ? input.contiguous() : input.contiguous(at::MemoryFormat::ChannelsLast));
  if (dino_) {
    // Frozen DINOv2 patch tokens (stride 14) as the coarsest feature map, in the ViT's
    // own storage dtype, handed to the decoder in its dtype.
    DinoV2 dino = dino_;  // module calls are non-const; the ViT is frozen
    const at::Tensor m = dino->FeatureMap(images.to(device_, dino->cls_token.scalar_type()));
    feats.push_back(m.to(decoder_dtype_).contiguous(at::MemoryFormat::ChannelsLast));
  }
  if (times) times->encoder_ms += Ms(t0);
  t0 = Clock::now();
  const size_t n = feats.size();
  if (n != levels_.size()) throw std::logic_error("FusedNet: feature / level count mismatch");
  std::vector<std::vector<int64_t>> sizes;
  for (const auto& t : feats) sizes.push_back({t.size(2), t.size(3)});
  at::Tensor out, context, result;
  for (size_t i = 0; i < n; ++i) {
    const Level& L = levels_[i];
    // Each feature map is released once its level has read it (bounded peak memory).
    at::Tensor f = std::move(feats[n - 1 - i]);
    if (f.scalar_type() != decoder_dtype_) f = f.to(decoder_dtype_);
    if (!f.is_contiguous(at::MemoryFormat::ChannelsLast)) f = f.contiguous(at::MemoryFormat::ChannelsLast);
    at::Tensor a = RunConv(f, L.block1_feat, false);
    f = at::Tensor();
    if (context.defined()) {
      if (!L.block1_ctx.weight.defined()) throw std::logic_error("FusedNet: context without block1 weights");
      a.add_(levels_[i - 1].context_folded ? context : RunConv(context, L.block1_ctx, false));
      context = at::Tensor();
    }
    at::Tensor x0 = RunConv(a.relu_(), L.block1_b, false);
    a = at::Tensor();
    at::Tensor h = x0;
    for (const auto& [dw, pw] : L.hidden) h = RunConv(RunConv(h, dw, true), pw, false);
    if (L.residual) h = L.hidden.empty() ? h * 2 : h.add_(x0);  // the 1/1.4 is in out_conv
    x0 = at::Tensor();
    const bool last = i + 1 == n;
    if (last && keypoints) {
      // Descriptions at the keypoints without the full-resolution grid: sampling is linear,
      // so sample(up(out) + W h + b) = sample(up(out)) + W sample(h) + b * (tap weights).
      const auto ts = Clock::now();
      const kernels::BilinearTaps taps = kernels::GridSampleTaps(keypoints->to(device_), h.size(2), h.size(3));
      const at::Tensor w = L.out_proto.weight.reshape({num_prototypes_, h.size(1)}).to(at::kFloat);
      result = at::matmul(kernels::GatherTaps(h, taps), w.t())
                   .add_(kernels::TapWeightSum(taps).unsqueeze(2) * L.out_proto.bias.to(at::kFloat));
      if (out.defined())
        result.add_(kernels::GatherTaps(
            out, kernels::ComposeUpsampleTaps(taps, h.size(2), h.size(3), out.size(2), out.size(3))));
      if (times) times->sample_ms += Ms(ts);
      break;
    }
    if (!out.defined()) {
      out = RunConv(h, L.out_proto, false).to(at::kFloat).contiguous(at::MemoryFormat::ChannelsLast);
    } else if (last && out.device().is_cpu() && num_prototypes_ > 1) {
      // The full-resolution grid: out += W_p h + b_p in place (NHWC rows are pixels), no
      // second D x H x W tensor.
      const int64_t pixels = h.size(0) * h.size(2) * h.size(3);
      at::Tensor o2 = out.permute({0, 2, 3, 1}).view({pixels, num_prototypes_});
      const at::Tensor h2 = h.permute({0, 2, 3, 1}).reshape({pixels, h.size(1)}).to(at::kFloat);
      const at::Tensor w2 = L.out_proto.weight.reshape({num_prototypes_, h.size(1)}).to(at::kFloat);
      o2.addmm_(h2, w2.t()).add_(L.out_proto.bias.to(at::kFloat));
    } else {
      out.add_(RunConv(h, L.out_proto, false));
    }
    if (!last) {
      const std::vector<int64_t>& size = sizes[n - 2 - i];
      context = at::upsample_bilinear2d(RunConv(h, L.context_folded ? L.context_next : L.out_context, false).to(at::kFloat),
                                        size, false)
                    .to(decoder_dtype_)
                    .contiguous(at::MemoryFormat::ChannelsLast);
      h = at::Tensor();
      if (keypoints && i + 2 == n) continue;  // the last level samples across this upsampling
      out = (mode_ == UpsampleMode::kBicubic ? at::upsample_bicubic2d(out, size, false)
                                             : at::upsample_bilinear2d(out, size, false))
                .contiguous(at::MemoryFormat::ChannelsLast);
    }
  }
  if (times) times->decoder_ms += Ms(t0);
  return keypoints ? result : out;  // the grid is channels-last: not copied to NCHW
}

std::string FusedNet::EngineSummary(int64_t height, int64_t width) const {
  const std::string dt = PrecisionName(precision_);
  std::string s = "encoder ";
  if (winograd_.defined())
    s += "fp32 oneDNN (" + winograd_.Plan(1, height, width) + ")";
  else
    s +=
        dt + (device_.is_cuda() ? " cuDNN (ATen)" : " ATen/oneDNN direct") + (first_conv_fp32_ ? " (conv 0 fp32)" : "");
  s += "; decoder " + std::string(decoder_dtype_ == at::kFloat ? "fp32" : PrecisionName(precision_));
  return s;
}

int FusedNet::FoldedContextLevels() const {
  return int(std::count_if(levels_.begin(), levels_.end(), [](const Level& l) { return l.context_folded; }));
}

double FusedNet::ConvFlops(int64_t H, int64_t W) const {
  // Spatial size of each VGG stage halves after a pool; decoder level i runs at the
  // size of feature n-1-i.
  double flops = 0;
  int64_t h = H, w = W;
  size_t pool = 0;
  std::vector<std::pair<int64_t, int64_t>> sizes;
  for (size_t i = 0; i < vgg_.size(); ++i) {
    const auto& c = vgg_[i];
    flops += 2.0 * h * w * c.weight.size(0) * c.weight.size(1) * c.kernel * c.kernel;
    if (pool < pool_after_.size() && pool_after_[pool] == int(i)) {
      sizes.emplace_back(h, w);
      ++pool;
      h /= 2;
      w /= 2;
    }
  }
  if (dino_) sizes.emplace_back(H / 14, W / 14);  // the DINOv2 level (ViT FLOPs not counted)
  for (size_t i = 0; i < levels_.size(); ++i) {
    // Plain variables, not a structured binding: C++17 lambdas cannot capture bindings (clang).
    const int64_t lh = sizes[sizes.size() - 1 - i].first, lw = sizes[sizes.size() - 1 - i].second;
    auto cf = [&](const Conv& c) { return 2.0 * lh * lw * c.weight.size(0) * c.weight.size(1) * c.kernel * c.kernel; };
    const Level& L = levels_[i];
    flops += cf(L.block1_feat) + cf(L.block1_b) + cf(L.out_proto) + cf(L.context_folded ? L.context_next : L.out_context);
    if (L.block1_ctx.weight.defined() && !levels_[i - 1].context_folded) flops += cf(L.block1_ctx);
    for (const auto& [a, b] : L.hidden) flops += cf(a) + cf(b);
  }
  return flops;
}

}  // namespace dedode::models
