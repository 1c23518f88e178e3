#include "dedode/models/state_dict.h"

#include <ATen/ATen.h>
#include <c10/core/GradMode.h>

#include <map>
#include <set>
#include <sstream>
#include <stdexcept>

namespace dedode::models {

std::string ShapeString(at::IntArrayRef shape) {
  std::ostringstream s;
  s << "[";
  for (size_t i = 0; i < shape.size(); ++i) s << (i ? ", " : "") << shape[i];
  s << "]";
  return s.str();
}

io::StateDict ModuleStateDict(const torch::nn::Module& module) {
  io::StateDict sd;
  sd.source = module.name();
  for (const auto& p : module.named_parameters(true)) sd.entries.emplace_back(p.key(), p.value());
  for (const auto& b : module.named_buffers(true)) sd.entries.emplace_back(b.key(), b.value());
  return sd;
}

void LoadStateDictStrict(torch::nn::Module& module, const io::StateDict& sd, const std::string& what) {
  std::map<std::string, at::Tensor> targets;
  for (auto& p : module.named_parameters(true)) targets[p.key()] = p.value();
  for (auto& b : module.named_buffers(true)) targets[b.key()] = b.value();

  std::vector<std::string> missing, unexpected, mismatched;
  std::set<std::string> seen;
  for (const auto& [key, t] : sd.entries) {
    seen.insert(key);
    auto it = targets.find(key);
    if (it == targets.end()) {
      unexpected.push_back(key);
      continue;
    }
    const at::Tensor& dst = it->second;
    if (dst.sizes() != t.sizes()) {
      mismatched.push_back(key + ": expected " + ShapeString(dst.sizes()) + ", got " + ShapeString(t.sizes()));
    } else if (at::isFloatingType(dst.scalar_type()) != at::isFloatingType(t.scalar_type())) {
      mismatched.push_back(key + ": expected a " + std::string(at::toString(dst.scalar_type())) + " tensor, got " +
                           at::toString(t.scalar_type()));
    }
  }
  for (const auto& [key, t] : targets)
    if (!seen.count(key)) missing.push_back(key);

  if (!missing.empty() || !unexpected.empty() || !mismatched.empty()) {
    std::ostringstream msg;
    msg << sd.source << ": does not fit " << what << " (strict state_dict loading)";
    auto list = [&](const char* title, const std::vector<std::string>& v) {
      if (v.empty()) return;
      msg << "\n  " << title << " (" << v.size() << "):";
      for (size_t i = 0; i < v.size() && i < 10; ++i) msg << "\n    " << v[i];
      if (v.size() > 10) msg << "\n    ...";
    };
    list("missing keys", missing);
    list("unexpected keys", unexpected);
    list("shape mismatches", mismatched);
    throw std::runtime_error(msg.str());
  }
  c10::NoGradGuard no_grad;
  for (const auto& [key, t] : sd.entries) {
    at::Tensor& dst = targets[key];
    dst.copy_(t.to(dst.device(), dst.scalar_type()));
  }
}

}  // namespace dedode::models
