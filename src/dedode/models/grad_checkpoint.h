// Gradient checkpointing for training (torch.utils.checkpoint, the re-entrant form): a
// segment of a network runs without keeping its activations for the backward pass, and
// the backward pass runs it again, with gradients, from the saved input. Memory falls to
// the segments' inputs plus one segment's activations; the time of one more forward pass
// is the price. The official DeDoDe training does not checkpoint: this is ours, for
// smaller machines (the v2 batch of 7 pairs at 512x512 needs ~62 GB in fp32 without it).
#pragma once

#include <ATen/core/Tensor.h>
#include <torch/nn/module.h>

#include <functional>
#include <vector>

namespace dedode::models {

// fn(input), checkpointed when grad mode is on (else simply fn(input)). `buffers` (the
// segment's BatchNorm running statistics) are put back after the rerun, so that they are
// updated once per step, as without checkpointing; the rerun uses the forward pass's CUDA
// autocast state. The parameters fn uses receive their gradients during the backward pass
// (they must be leaves, as a module's are); `input` needs no gradient of its own.
at::Tensor CheckpointedForward(const std::function<at::Tensor(const at::Tensor&)>& fn, const at::Tensor& input,
                               std::vector<at::Tensor> buffers);

// Switches checkpointing of every VGG stage (between its max-pools) and every ConvRefiner
// block inside `model` (detectors, descriptors B / G; DINOv2 is frozen and never kept).
// Gradients equal those without it (the rerun is the same arithmetic; bit for bit on the
// CPU in fp32, tested); only training with grad mode on is affected. Only a plain
// backward() reaches the parameters (not autograd::grad(), backward(inputs=...) or
// create_graph, which fail with a message). Returns the number of VGG encoders and
// ConvRefiners switched.
int SetGradientCheckpointing(torch::nn::Module& model, bool on);

}  // namespace dedode::models
