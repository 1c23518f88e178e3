// Strict state_dict loading into libtorch modules, like PyTorch's
// module.load_state_dict(sd, strict=True): every parameter and buffer must be present
// with the same shape, and the file must hold nothing else.
#pragma once

#include <torch/nn/module.h>

#include <string>
#include <vector>

#include "dedode/io/checkpoint.h"

namespace dedode::models {

// Throws std::runtime_error listing (up to 10 each) missing keys, unexpected keys and
// shape mismatches as "key: expected [..], got [..]", prefixed by sd.source and `what`.
void LoadStateDictStrict(torch::nn::Module& module, const io::StateDict& sd, const std::string& what);

// The module's own parameters and buffers as a StateDict (names = state_dict keys).
io::StateDict ModuleStateDict(const torch::nn::Module& module);

// "[64, 3, 3, 3]"
std::string ShapeString(at::IntArrayRef shape);

}  // namespace dedode::models
