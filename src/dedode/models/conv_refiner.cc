#include "dedode/models/conv_refiner.h"

#include <ATen/ATen.h>
#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/batchnorm.h>

#include <stdexcept>
#include <utility>
#include <vector>

#include "dedode/models/grad_checkpoint.h"

namespace dedode::models {

void ConvRefinerOptions::Check() const {
  if (in_dim < 1 || hidden_dim < 1 || out_dim < 1 || hidden_blocks < 0)
    throw std::invalid_argument("ConvRefinerOptions: dims must be >= 1 and hidden_blocks >= 0, got in " +
                                std::to_string(in_dim) + ", hidden " + std::to_string(hidden_dim) + ", out " +
                                std::to_string(out_dim) + ", blocks " + std::to_string(hidden_blocks));
  if (kernel_size < 1 || kernel_size % 2 == 0)
    throw std::invalid_argument("ConvRefinerOptions: kernel_size must be odd and >= 1, got " +
                                std::to_string(kernel_size));
}
namespace {

// ConvRefiner.create_block: conv (k x k, depthwise if dw) -> BN -> ReLU -> 1x1 conv.
torch::nn::Sequential MakeBlock(int in, int out, bool dw, int k) {
  namespace nn = torch::nn;
  if (dw && out % in != 0)
    throw std::invalid_argument("ConvRefiner: out_dim must be divisible by in_dim for depthwise");
  return nn::Sequential(nn::Conv2d(nn::Conv2dOptions(in, out, k).padding(k / 2).groups(dw ? in : 1)),
                        nn::BatchNorm2d(out), nn::ReLU(), nn::Conv2d(nn::Conv2dOptions(out, out, 1)));
}

}  // namespace

ConvRefinerImpl::ConvRefinerImpl(const ConvRefinerOptions& o) : options_(o) {
  o.Check();
  if (o.in_dim <= 0 || o.hidden_dim <= 0 || o.out_dim <= 0 || o.hidden_blocks < 0 || o.kernel_size <= 0 ||
      o.kernel_size % 2 == 0)
    throw std::invalid_argument("ConvRefiner: invalid options");
  block1 = register_module("block1", MakeBlock(o.in_dim, o.hidden_dim, false, 1));
  hidden_blocks = torch::nn::ModuleList();
  for (int i = 0; i < o.hidden_blocks; ++i) {
    blocks_.push_back(MakeBlock(o.hidden_dim, o.hidden_dim, true, o.kernel_size));
    hidden_blocks->push_back(blocks_.back());
  }
  register_module("hidden_blocks", hidden_blocks);
  out_conv = register_module("out_conv", torch::nn::Conv2d(torch::nn::Conv2dOptions(o.hidden_dim, o.out_dim, 1)));
}

at::Tensor ConvRefinerImpl::forward(const at::Tensor& feats) {
  const bool checkpoint = gradient_checkpointing && is_training();
  const auto run = [checkpoint](torch::nn::Sequential& block, const at::Tensor& x) {
    if (!checkpoint) return block->forward(x);
    std::vector<at::Tensor> buffers = block->buffers();
    // The holder is copied (a shared pointer): the backward pass may rerun it after this frame.
    return CheckpointedForward([block](const at::Tensor& in) mutable { return block->forward(in); }, x,
                               std::move(buffers));
  };
  at::Tensor x0 = run(block1, feats);
  at::Tensor x = x0;
  for (auto& b : blocks_) x = run(b, x);
  if (options_.residual) x = (x + x0) / 1.4;
  return out_conv->forward(x);
}

DecoderImpl::DecoderImpl(const std::vector<DecoderLevel>& levels, int num_prototypes)
    : levels_(levels), num_prototypes_(num_prototypes) {
  if (levels.empty()) throw std::invalid_argument("Decoder: no levels");
  layers = torch::nn::ModuleDict();
  for (const auto& l : levels) {
    if (l.refiner.out_dim <= num_prototypes)
      throw std::invalid_argument("Decoder level " + l.scale + ": out_dim must exceed num_prototypes");
    ConvRefiner r(l.refiner);
    layers->update({{l.scale, r.ptr()}});
    refiners_.push_back(r);
  }
  register_module("layers", layers);
}

std::pair<at::Tensor, at::Tensor> DecoderImpl::forward(const at::Tensor& features, const at::Tensor& context,
                                                       size_t index) {
  at::Tensor in = context.defined() ? at::cat({features, context}, 1) : features;
  at::Tensor out = refiners_.at(index)->forward(in);
  return {out.narrow(1, 0, num_prototypes_), out.narrow(1, num_prototypes_, out.size(1) - num_prototypes_)};
}

at::Tensor DecodeCoarseToFine(DecoderImpl& decoder, const std::vector<at::Tensor>& features, UpsampleMode mode) {
  const size_t n = features.size();
  if (n != decoder.num_levels())
    throw std::invalid_argument("DecodeCoarseToFine: " + std::to_string(n) + " feature maps for " +
                                std::to_string(decoder.num_levels()) + " decoder levels");
  at::Tensor out, context;
  for (size_t i = 0; i < n; ++i) {
    auto [delta, ctx] = decoder.forward(features[n - 1 - i], context, i);
    out = out.defined() ? out + delta.to(at::kFloat) : delta.to(at::kFloat);
    context = ctx;
    if (i + 1 < n) {
      const at::Tensor& next = features[n - 2 - i];
      const std::vector<int64_t> size = {next.size(2), next.size(3)};
      out = mode == UpsampleMode::kBicubic ? at::upsample_bicubic2d(out, size, /*align_corners=*/false)
                                           : at::upsample_bilinear2d(out, size, /*align_corners=*/false);
      context = at::upsample_bilinear2d(context.to(at::kFloat), size, /*align_corners=*/false);
    }
  }
  return out;
}

}  // namespace dedode::models
