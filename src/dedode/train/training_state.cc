#include "dedode/train/training_state.h"

#include <ATen/ATen.h>

#include <stdexcept>

#include "dedode/io/checkpoint.h"
#include "dedode/models/state_dict.h"

namespace dedode::train {
namespace {

std::string ParamKey(size_t group, size_t index) { return std::to_string(group) + "." + std::to_string(index); }

// `sd[key]` with the expected shape and dtype, or a message naming the file and key.
const at::Tensor& Expect(const io::StateDict& sd, const std::string& key, at::IntArrayRef shape, at::ScalarType dtype) {
  const at::Tensor* t = sd.Find(key);
  if (!t) throw std::runtime_error(sd.source + ": optimizer state has no '" + key + "'");
  if (t->sizes() != shape || t->scalar_type() != dtype)
    throw std::runtime_error(sd.source + ": optimizer state '" + key + "' is " + models::ShapeString(t->sizes()) + " " +
                             c10::toString(t->scalar_type()) + ", expected " + models::ShapeString(shape) + " " +
                             c10::toString(dtype));
  return *t;
}

}  // namespace

void SaveModuleState(const torch::nn::Module& module, const std::string& path) {
  io::SaveStateDict(models::ModuleStateDict(module), path);  // written to a temporary file and renamed
}

void LoadModuleState(torch::nn::Module& module, const std::string& path) {
  models::LoadStateDictStrict(module, io::LoadStateDict(path), "training checkpoint");
}

void SaveAdamWState(torch::optim::AdamW& optimizer, const std::string& path) {
  io::StateDict sd;
  auto& state = optimizer.state();
  const auto& groups = optimizer.param_groups();
  for (size_t g = 0; g < groups.size(); ++g) {
    const auto& params = groups[g].params();
    for (size_t i = 0; i < params.size(); ++i) {
      const auto it = state.find(c10::guts::to_string(params[i].unsafeGetTensorImpl()));
      if (it == state.end()) continue;  // never stepped (no gradient yet)
      const auto& s = static_cast<const torch::optim::AdamWParamState&>(*it->second);
      const std::string k = ParamKey(g, i);
      sd.entries.emplace_back(k + ".step", at::full({1}, s.step(), at::kLong));
      sd.entries.emplace_back(k + ".exp_avg", s.exp_avg().detach().cpu().contiguous());
      sd.entries.emplace_back(k + ".exp_avg_sq", s.exp_avg_sq().detach().cpu().contiguous());
      if (s.max_exp_avg_sq().defined())
        sd.entries.emplace_back(k + ".max_exp_avg_sq", s.max_exp_avg_sq().detach().cpu().contiguous());
    }
  }
  io::SaveStateDict(sd, path);
}

void LoadAdamWState(torch::optim::AdamW& optimizer, const std::string& path) {
  const io::StateDict sd = io::LoadStateDict(path);
  auto& state = optimizer.state();
  const auto& groups = optimizer.param_groups();
  size_t used = 0;
  ska::flat_hash_map<std::string, std::unique_ptr<torch::optim::OptimizerParamState>> loaded;
  for (size_t g = 0; g < groups.size(); ++g) {
    const auto& params = groups[g].params();
    for (size_t i = 0; i < params.size(); ++i) {
      const std::string k = ParamKey(g, i);
      if (!sd.Find(k + ".step")) continue;
      const at::Tensor& p = params[i];
      auto s = std::make_unique<torch::optim::AdamWParamState>();
      const int64_t step = Expect(sd, k + ".step", {1}, at::kLong).item<int64_t>();
      if (step < 0) throw std::runtime_error(sd.source + ": optimizer state '" + k + ".step' is negative");
      s->step(step);
      s->exp_avg(Expect(sd, k + ".exp_avg", p.sizes(), p.scalar_type()).to(p.device()).clone());
      s->exp_avg_sq(Expect(sd, k + ".exp_avg_sq", p.sizes(), p.scalar_type()).to(p.device()).clone());
      used += 3;
      if (sd.Find(k + ".max_exp_avg_sq")) {
        s->max_exp_avg_sq(Expect(sd, k + ".max_exp_avg_sq", p.sizes(), p.scalar_type()).to(p.device()).clone());
        ++used;
      }
      loaded[c10::guts::to_string(p.unsafeGetTensorImpl())] = std::move(s);
    }
  }
  if (used != sd.entries.size())
    throw std::runtime_error(sd.source + ": optimizer state holds " + std::to_string(sd.entries.size() - used) +
                             " entries for parameters this model does not have (another model or optimizer?)");
  state = std::move(loaded);
}

}  // namespace dedode::train
