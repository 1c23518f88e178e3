#include "dedode/models/grad_checkpoint.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/csrc/autograd/autograd.h>

#include <algorithm>
#include <functional>
#include <iostream>
#include <string>
#include <vector>

#include "dedode/models/descriptor.h"
#include "dedode/models/detector.h"
#include "dedode/models/presets.h"
#include "dedode/util/test_util.h"

namespace dedode::models {
namespace {

VGG19 VggOf(DeDoDeDetector& n) { return n->encoder; }
VGG19 VggOf(DeDoDeDescriptor& n) { return n->vgg; }

struct StepResult {
  at::Tensor out;
  std::vector<std::pair<std::string, at::Tensor>> grads, buffers;
};

// One training forward + backward of `model` (train mode, BatchNorm batch statistics) on a
// fixed batch, with or without checkpointing.
template <typename Net>
StepResult Step(Net& model, bool checkpointing) {
  model->train();
  SetGradientCheckpointing(*model, checkpointing);
  at::manual_seed(3);
  const at::Tensor x = at::randn({2, 3, 48, 64});
  StepResult r;
  r.out = model->forward(x);
  // A loss that weighs every output differently (a plain sum would hide swapped gradients).
  const at::Tensor w = at::linspace(-1, 1, r.out.numel()).view(r.out.sizes());
  (r.out * w).sum().backward();
  for (const auto& p : model->named_parameters()) r.grads.emplace_back(p.key(), p.value().grad().clone());
  for (const auto& b : model->named_buffers()) r.buffers.emplace_back(b.key(), b.value().clone());
  r.out = r.out.detach();
  return r;
}

template <typename Net>
void ExpectSameStep(const DecoderConfig& config) {
  at::manual_seed(1);
  Net plain(config);
  at::manual_seed(1);
  Net checkpointed(config);
  const StepResult a = Step(plain, false), b = Step(checkpointed, true);
  {  // it is on: the encoder's stages and the refiner blocks come out of the checkpoint node
    const at::Tensor x = at::randn({1, 3, 32, 32});
    const auto name = [](const at::Tensor& t) { return t.grad_fn() ? t.grad_fn()->name() : std::string("none"); };
    const std::vector<at::Tensor> feats = VggOf(checkpointed)->forward(x);
    for (const at::Tensor& f : feats) EXPECT_NE(name(f).find("CheckpointFunction"), std::string::npos) << name(f);
    EXPECT_EQ(name(VggOf(plain)->forward(x)[0]).find("CheckpointFunction"), std::string::npos);
  }
  EXPECT_TRUE(at::equal(a.out, b.out));
  ASSERT_EQ(a.grads.size(), b.grads.size());
  double worst = 0;
  for (size_t i = 0; i < a.grads.size(); ++i) {
    ASSERT_EQ(a.grads[i].first, b.grads[i].first);
    ASSERT_TRUE(b.grads[i].second.defined()) << b.grads[i].first;
    const double scale = a.grads[i].second.abs().max().item<double>() + 1e-12;
    const double e = test::MaxAbsDiff(a.grads[i].second, b.grads[i].second) / scale;
    EXPECT_LT(e, 1e-5) << a.grads[i].first;
    worst = std::max(worst, e);
  }
  // The running statistics are updated once, not once more by the rerun.
  for (size_t i = 0; i < a.buffers.size(); ++i)
    EXPECT_TRUE(at::equal(a.buffers[i].second, b.buffers[i].second)) << a.buffers[i].first;
  std::cout << "[checkpoint] " << config.name << ": " << a.grads.size() << " gradients, worst relative difference "
            << worst << "\n";
}

// Checkpointing changes memory, not arithmetic: the same outputs, every parameter's gradient
// (the encoder's first stage too, whose input, the images, needs no gradient) and the same
// BatchNorm running statistics as the plain step.
TEST(GradientCheckpointing, DetectorAndDescriptorGradientsEqualThePlainStep) {
  ExpectSameStep<DeDoDeDetector>(DetectorTinyConfig());
  ExpectSameStep<DeDoDeDescriptor>(DescriptorTinyConfig());
}

// Outside training (eval mode or no grad mode) nothing is checkpointed and nothing changes.
TEST(GradientCheckpointing, OnlyTrainingWithGradientsIsAffected) {
  at::manual_seed(1);
  DeDoDeDetector net(DetectorTinyConfig());
  net->eval();
  const at::Tensor x = at::randn({1, 3, 32, 32});
  const at::Tensor plain = net->forward(x);
  SetGradientCheckpointing(*net, true);
  EXPECT_TRUE(at::equal(net->forward(x), plain));
  net->train();
  at::NoGradGuard no_grad;
  const at::Tensor y = net->forward(x);
  EXPECT_FALSE(y.requires_grad());
  const std::function<at::Tensor(const at::Tensor&)> twice = [](const at::Tensor& t) { return t * 2; };
  EXPECT_TRUE(at::equal(CheckpointedForward(twice, x, {}), x * 2));
}

// What the re-entrant form cannot do fails with a message: autograd::grad() (the nested
// backward writes .grad instead) and double backward; a segment without anything that needs
// a gradient (frozen parameters, an input without one) passes through the backward pass.
TEST(GradientCheckpointing, UnsupportedUsesFailClearlyAndFrozenSegmentsPass) {
  at::manual_seed(1);
  DeDoDeDetector net(DetectorTinyConfig());
  net->train();
  SetGradientCheckpointing(*net, true);
  const at::Tensor x = at::randn({1, 3, 32, 32});
  const at::Tensor loss = net->forward(x).square().mean();
  // Outside every segment, but its gradient flows back through the finer levels' blocks.
  const at::Tensor w = net->named_parameters()["decoder.layers.8.out_conv.weight"];
  test::ExpectError<c10::Error>([&] { torch::autograd::grad({loss}, {w}); }, {"backward() only"});
  const at::Tensor loss2 = net->forward(x).square().mean();
  test::ExpectError<c10::Error>(
      [&] { torch::autograd::backward({loss2}, {}, /*keep_graph=*/true, /*create_graph=*/true); }, {"create_graph"});
  for (auto& p : net->parameters()) p.set_requires_grad(false);
  net->zero_grad();
  const at::Tensor frozen = net->forward(x).square().mean();
  EXPECT_NO_THROW(frozen.backward());
}

}  // namespace
}  // namespace dedode::models
