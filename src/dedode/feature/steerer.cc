#include "dedode/feature/steerer.h"

#include <ATen/ATen.h>

#include <cmath>
#include <filesystem>
#include <stdexcept>
#include <utility>

#include "dedode/io/checkpoint.h"
#include "dedode/io/pickle.h"
#include "dedode/models/weights.h"

namespace dedode::feature {

at::Tensor C4PermGenerator(int dim) {
  if (dim <= 0 || dim % 4 != 0)
    throw std::invalid_argument("C4 steerer: the description dimension must be a positive multiple of 4, got " +
                                std::to_string(dim));
  at::Tensor g = at::zeros({dim, dim}, at::kFloat);
  auto a = g.accessor<float, 2>();
  for (int b = 0; b < dim; b += 4)
    for (int r = 0; r < 4; ++r) a[b + r][b + (r + 1) % 4] = 1;
  return g;
}

at::Tensor SO2SpreadGenerator(int dim) {
  const int q = dim / 14;
  if (dim <= 0 || q < 1)
    throw std::invalid_argument("SO2 steerer: the description dimension must be at least 14, got " +
                                std::to_string(dim));
  at::Tensor g = at::zeros({dim, dim}, at::kFloat);
  auto a = g.accessor<float, 2>();
  int b = dim - 12 * q;  // the leading zero block
  for (int j = 1; j <= 6; ++j)
    for (int k = 0; k < q; ++k, b += 2) {
      a[b][b + 1] = float(j);
      a[b + 1][b] = -float(j);
    }
  return g;
}

at::Tensor ExponentiateGenerator(const at::Tensor& lie_generator, double angle) {
  return at::linalg_matrix_exp(lie_generator.to(at::kDouble) * angle).to(at::kFloat);
}

namespace {

int ParseOrder(const std::string& text, const std::string& spec) {
  try {
    size_t used = 0;
    const int k = std::stoi(text, &used);
    if (used == text.size() && k >= 1 && k <= 360) return k;
  } catch (const std::exception&) {}
  throw std::invalid_argument("--steerer " + spec + ": the order must be an integer in [1, 360], got '" + text + "'");
}

at::Tensor LoadSteererTensor(const std::string& path, int dim) {
  const io::PickleValuePtr root = io::LoadTorchPickle(path);
  const at::Tensor* t = io::TensorOf(*root);
  if (!t) throw std::runtime_error(path + ": expected a torch-saved tensor (a steerer), found " + root->Describe());
  if (t->dim() != 2 || t->size(0) != dim || t->size(1) != dim)
    throw std::runtime_error(path + ": steerer is " + std::to_string(t->dim()) + "-d " +
                             (t->dim() == 2 ? std::to_string(t->size(0)) + "x" + std::to_string(t->size(1)) : "") +
                             ", expected " + std::to_string(dim) + "x" + std::to_string(dim) +
                             " for these descriptions");
  return t->to(at::kFloat).contiguous();
}

// A spec split into its base (C4, SO2 or a file) and the digits after a last ':' ("" if none).
std::pair<std::string, std::string> SplitSpec(const std::string& spec) {
  const size_t colon = spec.rfind(':');
  if (colon != std::string::npos && colon + 1 < spec.size() &&
      spec.find_first_not_of("0123456789", colon + 1) == std::string::npos)
    return {spec.substr(0, colon), spec.substr(colon + 1)};
  return {spec, ""};
}

}  // namespace

void CheckSteererSpec(const std::string& spec) {
  const auto [base, order_text] = SplitSpec(spec);
  if (!order_text.empty()) ParseOrder(order_text, spec);
  if (base == "C4") {
    if (!order_text.empty() && ParseOrder(order_text, spec) != 4)
      throw std::invalid_argument("--steerer " + spec + ": C4 has order 4");
    return;
  }
  if (base != "SO2" && !std::filesystem::is_regular_file(base))
    throw std::invalid_argument("--steerer '" + spec + "': not C4, SO2[:order] or an existing steerer file");
}

bool IsBuiltInSteererSpec(const std::string& spec) {
  const auto [base, order_text] = SplitSpec(spec);
  if (base != "C4" && base != "SO2") return false;
  if (order_text.empty()) return spec == base;  // "SO2:" (a colon without digits) is not a spec
  try {
    const int order = ParseOrder(order_text, spec);
    return base == "SO2" || order == 4;
  } catch (const std::invalid_argument&) {
    return false;
  }
}

Steerer MakeSteerer(const std::string& spec, int dim) {
  const auto [base, order_text] = SplitSpec(spec);
  Steerer s;
  s.name = spec;
  if (base == "C4") {
    s.order = order_text.empty() ? 4 : ParseOrder(order_text, spec);
    if (s.order != 4) throw std::invalid_argument("--steerer " + spec + ": C4 has order 4");
    s.step = C4PermGenerator(dim);
    return s;
  }
  if (base == "SO2") {
    s.order = order_text.empty() ? 8 : ParseOrder(order_text, spec);
    s.step = ExponentiateGenerator(SO2SpreadGenerator(dim), 2 * M_PI / s.order);
    return s;
  }
  if (!std::filesystem::is_regular_file(base))
    throw std::invalid_argument("--steerer '" + spec + "': not C4, SO2[:order] or an existing steerer file");
  const at::Tensor g = LoadSteererTensor(base, dim);
  const bool skew = (g + g.t()).abs().max().item<float>() <= 1e-6f * std::max(1.0f, g.abs().max().item<float>());
  if (skew) {
    s.order = order_text.empty() ? 8 : ParseOrder(order_text, spec);
    s.step = ExponentiateGenerator(g, 2 * M_PI / s.order);
  } else {
    s.order = order_text.empty() ? 4 : ParseOrder(order_text, spec);
    s.step = g;
  }
  return s;
}

std::string DefaultSteererSpec(const std::string& descriptor) {
  const std::string n = std::filesystem::path(descriptor).filename().string();
  if (n == "B-C4" || n == "G-C4" || n == "B_C4_Perm_descriptor_setting_C.pth" ||
      n == "G_C4_Perm_descriptor_setting_C.pth")
    return "C4";
  if (n == "B-SO2" || n == "G-SO2" || n == "B_SO2_Spread_descriptor_setting_C.pth" ||
      n == "G_SO2_Spread_descriptor_setting_C.pth")
    return "SO2:8";
  // The bundled S (round 2) was trained with the SO2 Spread steerer
  // (configs/train_descriptor_S2.json, docs/MODEL.md): its alias, or a path to that file.
  if (descriptor == "S") return "SO2:8";
  const std::string bundled = models::FindBundledModel(models::kBundledDescriptor);
  std::error_code ec;
  if (!bundled.empty() && std::filesystem::equivalent(descriptor, bundled, ec)) return "SO2:8";
  return "";
}

std::optional<std::string> KnownSteererSpec(const std::string& descriptor) {
  const std::string spec = DefaultSteererSpec(descriptor);
  if (!spec.empty()) return spec;
  const std::string n = std::filesystem::path(descriptor).filename().string();
  if (n == "B" || n == "G" || n == "B-upright" || n == "G-upright" || n == "S-upright" ||
      n == "dedode_descriptor_B.pth" || n == "dedode_descriptor_G.pth")
    return std::string();
  const std::string upright = models::FindBundledModel(models::kBundledUprightDescriptor);
  std::error_code ec;
  if (!upright.empty() && std::filesystem::equivalent(descriptor, upright, ec)) return std::string();
  return std::nullopt;
}

at::Tensor Steer(const at::Tensor& descriptions, const Steerer& steerer, int power) {
  if (!steerer.step.defined()) throw std::invalid_argument("Steer: empty steerer");
  if (power < 0)  // the inverse turn is the power order - k (a generator of finite order)
    throw std::invalid_argument("Steer: power must be >= 0, got " + std::to_string(power));
  if (descriptions.size(-1) != steerer.step.size(0))
    throw std::invalid_argument("Steer: descriptions of dimension " + std::to_string(descriptions.size(-1)) +
                                " for a " + std::to_string(steerer.step.size(0)) + "-d steerer");
  at::Tensor d = descriptions;
  const at::Tensor g = steerer.step.to(descriptions.device(), descriptions.scalar_type());
  for (int p = 0; p < power; ++p) d = at::linear(d, g);
  return d;
}

}  // namespace dedode::feature
