#include "dedode/models/lightglue.h"

#include <ATen/ATen.h>
#include <c10/core/GradMode.h>
#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/normalization.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <map>
#include <set>
#include <stdexcept>

#include "dedode/models/presets.h"
#include "dedode/models/state_dict.h"

namespace dedode::models {

void LightGlueConfig::Check() const {
  if (input_dim < 1) throw std::invalid_argument("LightGlue: input_dim must be >= 1, got " + std::to_string(input_dim));
  if (descriptor_dim < 2)
    throw std::invalid_argument("LightGlue: descriptor_dim must be >= 2, got " + std::to_string(descriptor_dim));
  if (n_layers < 1) throw std::invalid_argument("LightGlue: n_layers must be >= 1, got " + std::to_string(n_layers));
  if (num_heads < 1 || descriptor_dim % num_heads != 0 || (descriptor_dim / num_heads) % 2 != 0)
    throw std::invalid_argument("LightGlue: num_heads (" + std::to_string(num_heads) +
                                ") must divide descriptor_dim (" + std::to_string(descriptor_dim) +
                                ") into an even head dimension");
}

float LightGlueConfidenceThreshold(int64_t layer, int64_t n_layers) {
  const double t = 0.8 + 0.1 * std::exp(-4.0 * double(layer) / double(n_layers));
  return float(std::clamp(t, 0.0, 1.0));
}

torch::nn::Sequential MakeLightGlueFfn(int64_t dim) {
  return torch::nn::Sequential(torch::nn::Linear(2 * dim, 2 * dim),
                               torch::nn::LayerNorm(torch::nn::LayerNormOptions({2 * dim}).elementwise_affine(true)),
                               torch::nn::GELU(), torch::nn::Linear(2 * dim, dim));
}

LightGluePosEncImpl::LightGluePosEncImpl(int64_t head_dim) {
  Wr = register_module("Wr", torch::nn::Linear(torch::nn::LinearOptions(2, head_dim / 2).bias(false)));
}

LightGlueTokenConfidenceImpl::LightGlueTokenConfidenceImpl(int64_t dim) {
  token = register_module("token", torch::nn::Sequential(torch::nn::Linear(dim, 1), torch::nn::Sigmoid()));
}

torch::nn::Linear LightGlueTokenConfidenceImpl::linear() const {
  return torch::nn::Linear(std::dynamic_pointer_cast<torch::nn::LinearImpl>(token->ptr(0)));
}

LightGlueSelfBlockImpl::LightGlueSelfBlockImpl(int64_t dim) {
  Wqkv = register_module("Wqkv", torch::nn::Linear(dim, 3 * dim));
  out_proj = register_module("out_proj", torch::nn::Linear(dim, dim));
  ffn = register_module("ffn", MakeLightGlueFfn(dim));
}

LightGlueCrossBlockImpl::LightGlueCrossBlockImpl(int64_t dim) {
  to_qk = register_module("to_qk", torch::nn::Linear(dim, dim));
  to_v = register_module("to_v", torch::nn::Linear(dim, dim));
  to_out = register_module("to_out", torch::nn::Linear(dim, dim));
  ffn = register_module("ffn", MakeLightGlueFfn(dim));
}

LightGlueLayerImpl::LightGlueLayerImpl(int64_t dim) {
  self_attn = register_module("self_attn", LightGlueSelfBlock(dim));
  cross_attn = register_module("cross_attn", LightGlueCrossBlock(dim));
}

LightGlueAssignmentImpl::LightGlueAssignmentImpl(int64_t dim) {
  matchability = register_module("matchability", torch::nn::Linear(dim, 1));
  final_proj = register_module("final_proj", torch::nn::Linear(dim, dim));
}

LightGlueImpl::LightGlueImpl(const LightGlueConfig& config) : config_(config) {
  config_.Check();
  const int64_t d = config_.descriptor_dim;
  if (config_.input_dim != d) input_proj = register_module("input_proj", torch::nn::Linear(config_.input_dim, d));
  posenc = register_module("posenc", LightGluePosEnc(config_.head_dim()));
  transformers = register_module("transformers", torch::nn::ModuleList());
  log_assignment = register_module("log_assignment", torch::nn::ModuleList());
  token_confidence = register_module("token_confidence", torch::nn::ModuleList());
  for (int64_t i = 0; i < config_.n_layers; ++i) {
    transformers->push_back(LightGlueLayer(d));
    log_assignment->push_back(LightGlueAssignment(d));
    if (i + 1 < config_.n_layers) token_confidence->push_back(LightGlueTokenConfidence(d));
  }
  std::vector<float> th;
  for (int64_t i = 0; i < config_.n_layers; ++i) th.push_back(LightGlueConfidenceThreshold(i, config_.n_layers));
  confidence_thresholds = register_buffer("confidence_thresholds", at::tensor(th, at::kFloat));
}

LightGlueLayer LightGlueImpl::layer(int64_t i) const {
  return LightGlueLayer(std::dynamic_pointer_cast<LightGlueLayerImpl>(transformers->ptr(i)));
}

LightGlueAssignment LightGlueImpl::assignment(int64_t i) const {
  return LightGlueAssignment(std::dynamic_pointer_cast<LightGlueAssignmentImpl>(log_assignment->ptr(i)));
}

torch::nn::Linear LightGlueImpl::token(int64_t i) const {
  return std::dynamic_pointer_cast<LightGlueTokenConfidenceImpl>(token_confidence->ptr(i))->linear();
}

namespace {

bool StartsWith(const std::string& s, const std::string& p) { return s.compare(0, p.size(), p) == 0; }

// "self_attn.3.Wqkv.weight" -> "transformers.3.self_attn.Wqkv.weight" (the released files'
// names; the official loader's str.replace, without its prefix clash at >= 11 layers).
std::string RenameReleased(const std::string& key, bool* renamed) {
  for (const char* block : {"self_attn.", "cross_attn."}) {
    const std::string b = block;
    if (!StartsWith(key, b)) continue;
    size_t p = b.size(), q = p;
    while (q < key.size() && std::isdigit(static_cast<unsigned char>(key[q]))) ++q;
    if (q == p || q >= key.size() || key[q] != '.') continue;
    *renamed = true;
    return "transformers." + key.substr(p, q - p) + "." + b + key.substr(q + 1);
  }
  return key;
}

// The state_dict under LightGlue's own names: glue-factory's "matcher." prefix removed
// (other pipeline parts dropped and counted), released names renamed.
io::StateDict Canonical(const io::StateDict& sd, LightGlueLoadReport* report) {
  bool matcher_prefix = false;
  for (const auto& [k, t] : sd.entries) matcher_prefix |= StartsWith(k, "matcher.");
  io::StateDict out;
  out.source = sd.source;
  bool renamed = false;
  for (const auto& [k, t] : sd.entries) {
    std::string key = k;
    if (matcher_prefix) {
      if (!StartsWith(key, "matcher.")) {
        ++report->ignored_keys;
        continue;
      }
      key = key.substr(8);
    }
    out.entries.emplace_back(RenameReleased(key, &renamed), t);
  }
  report->layout = matcher_prefix ? "glue-factory" : renamed ? "released" : "official";
  return out;
}

const at::Tensor& Need(const io::StateDict& sd, const std::string& key, int64_t dims) {
  const at::Tensor* t = sd.Find(key);
  if (!t) throw std::runtime_error(sd.source + ": not a LightGlue checkpoint: no '" + key + "'");
  if (t->dim() != dims)
    throw std::runtime_error(sd.source + ": '" + key + "' has shape " + ShapeString(t->sizes()) + ", expected " +
                             std::to_string(dims) + " dimensions");
  return *t;
}

LightGlueConfig InferCanonical(const io::StateDict& sd) {
  LightGlueConfig c;
  std::set<int64_t> layers;
  for (const auto& [k, t] : sd.entries) {
    if (!StartsWith(k, "transformers.")) continue;
    size_t p = 13, q = p;
    while (q < k.size() && std::isdigit(static_cast<unsigned char>(k[q]))) ++q;
    if (q > p && q - p < 6) layers.insert(std::stoll(k.substr(p, q - p)));
  }
  if (layers.empty()) {
    const std::string kind = GuessCheckpointKind(sd);
    throw std::runtime_error(sd.source + ": not a LightGlue checkpoint (no transformers.{i} / self_attn.{i} keys" +
                             (kind == "unknown" ? std::string(")") : "; its keys look like a DeDoDe " + kind + ")"));
  }
  c.n_layers = int64_t(layers.size());
  if (*layers.rbegin() != c.n_layers - 1)
    throw std::runtime_error(sd.source + ": LightGlue layers are not numbered 0.." + std::to_string(c.n_layers - 1) +
                             " (largest index " + std::to_string(*layers.rbegin()) + ")");
  const at::Tensor& wqkv = Need(sd, "transformers.0.self_attn.Wqkv.weight", 2);
  c.descriptor_dim = wqkv.size(1);
  if (wqkv.size(0) != 3 * c.descriptor_dim)
    throw std::runtime_error(sd.source + ": transformers.0.self_attn.Wqkv.weight has shape " +
                             ShapeString(wqkv.sizes()) + ", expected [3 d, d]");
  const at::Tensor& wr = Need(sd, "posenc.Wr.weight", 2);
  if (wr.size(1) == 4)
    throw std::runtime_error(sd.source + ": this LightGlue encodes scale and orientation (posenc.Wr.weight " +
                             ShapeString(wr.sizes()) +
                             ", add_scale_ori, e.g. SIFT weights); DeDoDe keypoints have neither");
  if (wr.size(1) != 2 || wr.size(0) < 1 || c.descriptor_dim % (2 * wr.size(0)) != 0)
    throw std::runtime_error(sd.source + ": posenc.Wr.weight has shape " + ShapeString(wr.sizes()) +
                             ", expected [head_dim / 2, 2] with head_dim dividing " + std::to_string(c.descriptor_dim));
  c.num_heads = c.descriptor_dim / (2 * wr.size(0));
  c.input_dim = c.descriptor_dim;
  if (const at::Tensor* ip = sd.Find("input_proj.weight")) {
    if (ip->dim() != 2 || ip->size(0) != c.descriptor_dim)
      throw std::runtime_error(sd.source + ": input_proj.weight has shape " + ShapeString(ip->sizes()) +
                               ", expected [" + std::to_string(c.descriptor_dim) + ", input_dim]");
    c.input_dim = ip->size(1);
  }
  c.Check();
  // The keys and tensors declare the network's size; a real checkpoint stores every
  // parameter. A module far larger than the distinct tensor data the file holds (a small file
  // naming thousands of layers over one shared tensor) is refused before it is built.
  std::set<const void*> storages;
  int64_t stored = 0;
  for (const auto& [k, t] : sd.entries)
    if (t.defined() && storages.insert(t.storage().unsafeGetStorageImpl()).second)
      stored += int64_t(t.storage().nbytes());
  // In double: the widths come from tensor shapes, which stride-0 views can make huge.
  const double d = double(c.descriptor_dim);
  const double module_bytes = 4 * (double(c.n_layers) * 19 * d * d  // per layer: self 4 d^2, cross 3 d^2, MLPs 12 d^2
                                   + d * double(c.input_dim));      // input_proj
  if (module_bytes > 4 * double(stored) + double(int64_t(64) << 20))
    throw std::runtime_error(sd.source + ": declares a LightGlue of " + std::to_string(c.n_layers) +
                             " layers of width " + std::to_string(c.descriptor_dim) + ", input " +
                             std::to_string(c.input_dim) + " (~" + std::to_string(int64_t(module_bytes / 1048576)) +
                             " MiB of parameters) but holds " + std::to_string(stored >> 20) +
                             " MiB of tensors: refused as an allocation-amplifying file");
  return c;
}

}  // namespace

LightGlue LoadLightGlue(const io::StateDict& file_sd, LightGlueLoadReport* report) {
  LightGlueLoadReport local;
  LightGlueLoadReport& r = report ? *report : local;
  r = {};
  io::StateDict sd = Canonical(file_sd, &r);
  const LightGlueConfig config = InferCanonical(sd);
  LightGlue net(config);
  // The thresholds are a function of n_layers; files saved from the module carry them
  // (the official loader then keeps the file's values, and so does this one).
  r.file_thresholds = sd.Contains("confidence_thresholds");
  if (!r.file_thresholds) {
    io::StateDict own = ModuleStateDict(*net);
    for (const auto& [k, t] : own.entries)
      if (k == "confidence_thresholds") sd.entries.emplace_back(k, t.clone());
  }
  LoadStateDictStrict(*net, sd,
                      "a LightGlue with " + std::to_string(config.n_layers) + " layers, descriptor_dim " +
                          std::to_string(config.descriptor_dim) + ", input_dim " + std::to_string(config.input_dim));
  for (const auto& [k, t] : sd.entries)
    if (at::isFloatingType(t.scalar_type()) && !at::isfinite(t.to(at::kFloat)).all().item<bool>())
      throw std::runtime_error(file_sd.source + ": '" + k + "' holds NaN or infinite values");
  net->eval();
  return net;
}

LightGlue LoadLightGlue(const std::string& path, LightGlueLoadReport* report) {
  return LoadLightGlue(io::LoadStateDict(path), report);
}

}  // namespace dedode::models
