// Loading torch.save checkpoints (zip format) without Python, through the restricted
// unpickler (pickle.h). Mirrors torch.load(path, map_location="cpu", weights_only=True)
// for state_dicts: only OrderedDict / dict containers, tensors rebuilt by
// torch._utils._rebuild_tensor_v2 / _rebuild_parameter, and typed storages are accepted.
#pragma once

#include <ATen/core/Tensor.h>

#include <string>
#include <vector>

#include "dedode/io/pickle.h"

namespace dedode::io {

// A flat name -> tensor mapping in file order (what nn.Module.state_dict() produces).
struct StateDict {
  std::string source;                                       // file path, for messages
  std::vector<std::pair<std::string, at::Tensor>> entries;  // in file order

  const at::Tensor* Find(const std::string& key) const;
  bool Contains(const std::string& key) const { return Find(key) != nullptr; }
  size_t size() const { return entries.size(); }
  // Total number of elements over all floating-point tensors.
  int64_t NumParameters() const;
};

struct CheckpointOptions {
  // Key of the nested state_dict to take when the file holds e.g. {"model": state_dict};
  // empty = take the top level if it is a state_dict, else the only nested one, else one
  // of "state_dict", "model", "model_state_dict", "weights".
  std::string nested_key;
  PickleLimits limits;  // bounds for the unpickler
  void Check() const;   // throws std::invalid_argument naming the bad option
};

// Loads the pickled object tree of a torch.save file; tensors appear as kObject values of
// type "torch.Tensor" whose payload is an at::Tensor (see TensorOf).
PickleValuePtr LoadTorchPickle(const std::string& path, const PickleLimits& limits = {});

// The tensor inside a kObject "torch.Tensor" value, or nullptr.
const at::Tensor* TensorOf(const PickleValue& v);

// Loads a checkpoint's state_dict (tensors on CPU, in their stored dtype).
StateDict LoadStateDict(const std::string& path, const CheckpointOptions& options = {});

// Writes `sd` as a torch.save zip file (protocol-2 data.pkl: an OrderedDict of tensors
// rebuilt by torch._utils._rebuild_tensor_v2 from typed storages) that Python's
// torch.load and our LoadStateDict read. Each tensor is stored contiguous on CPU.
void SaveStateDict(const StateDict& sd, const std::string& path, const std::string& archive_name = "archive");

}  // namespace dedode::io
