// Training checkpoints in the same restricted format as the weights: the model's and the
// AdamW optimiser's state as torch.save-style state_dicts (io::SaveStateDict), read back
// through io::LoadStateDict (the restricted unpickler, bounded reads). A resume file is
// as untrusted as a download, so nothing here goes through torch::load / TorchScript.
//
// Optimiser keys: "<group>.<index>.step" (int64, shape (1)), ".exp_avg", ".exp_avg_sq" and,
// with amsgrad, ".max_exp_avg_sq", for the parameters in param_groups order. Learning
// rates are not stored: the trainer sets them from the schedule every step.
#pragma once

#include <torch/nn/module.h>
#include <torch/optim/adamw.h>

#include <string>

namespace dedode::train {

// The module's parameters and buffers (official key names) / loaded strictly (every key,
// shape and dtype must agree), onto the tensors' current device.
void SaveModuleState(const torch::nn::Module& module, const std::string& path);
void LoadModuleState(torch::nn::Module& module, const std::string& path);

// AdamW's per-parameter state; loading requires the same parameter groups and shapes and
// replaces the optimiser's state.
void SaveAdamWState(torch::optim::AdamW& optimizer, const std::string& path);
void LoadAdamWState(torch::optim::AdamW& optimizer, const std::string& path);

}  // namespace dedode::train
