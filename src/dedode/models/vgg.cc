#include "dedode/models/vgg.h"

#include <ATen/ATen.h>
#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/batchnorm.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/pooling.h>

#include <stdexcept>
#include <utility>

#include "dedode/models/grad_checkpoint.h"

namespace dedode::models {

VGG19Impl::VGG19Impl(const std::array<int, 4>& w) {
  namespace nn = torch::nn;
  // torchvision cfg "E" (VGG19); features[:40] ends with the fourth max-pool.
  const int cfg[] = {w[0], w[0], 0, w[1], w[1], 0, w[2], w[2], w[2], w[2], 0, w[3], w[3], w[3], w[3], 0};
  for (int c : w)
    if (c < 1) throw std::invalid_argument("VGG19: stage widths must be >= 1");
  layers = nn::ModuleList();
  int in = 3;
  for (int c : cfg) {
    if (c == 0) {
      layers->push_back(nn::MaxPool2d(nn::MaxPool2dOptions(2).stride(2)));
      kinds_.push_back('m');
    } else {
      layers->push_back(nn::Conv2d(nn::Conv2dOptions(in, c, 3).padding(1)));
      layers->push_back(nn::BatchNorm2d(c));
      layers->push_back(nn::ReLU());
      kinds_.insert(kinds_.end(), {'c', 'b', 'r'});
      in = c;
    }
  }
  register_module("layers", layers);
}

at::Tensor VGG19Impl::RunLayers(size_t begin, size_t end, at::Tensor x) {
  for (size_t i = begin; i < end; ++i) {
    switch (kinds_[i]) {
      case 'c':
        x = layers[i]->as<torch::nn::Conv2d>()->forward(x);
        break;
      case 'b':
        x = layers[i]->as<torch::nn::BatchNorm2d>()->forward(x);
        break;
      case 'r':
        x = at::relu_(x);
        break;
    }
  }
  return x;
}

std::vector<at::Tensor> VGG19Impl::forward(const at::Tensor& input) {
  std::vector<at::Tensor> feats;
  at::Tensor x = input;
  const bool checkpoint = gradient_checkpointing && is_training();
  size_t begin = 0;
  for (size_t i = 0; i < kinds_.size(); ++i) {
    if (kinds_[i] != 'm') continue;
    // One stage: the layers since the last pool.
    if (checkpoint) {
      std::vector<at::Tensor> buffers;
      for (size_t j = begin; j < i; ++j)
        for (const at::Tensor& b : layers[j]->buffers()) buffers.push_back(b);
      // The lambda keeps the module alive (the backward pass may rerun it after this call).
      std::shared_ptr<torch::nn::Module> keep = weak_from_this().lock();
      x = CheckpointedForward(
          [this, keep, begin, i](const at::Tensor& in) {
            (void)keep;
            return RunLayers(begin, i, in);
          },
          x, std::move(buffers));
    } else {
      x = RunLayers(begin, i, x);
    }
    feats.push_back(x);
    // The output of the last pool is never used (official code computes and drops it).
    if (feats.size() < 4) x = at::max_pool2d(x, {2, 2}, {2, 2});
    begin = i + 1;
  }
  return feats;
}

}  // namespace dedode::models
