#include "dedode/feature/steered_matcher.h"

#include <ATen/ATen.h>
#include <ATen/CPUGeneratorImpl.h>

#include <stdexcept>
#include <utility>
#include <vector>

#include "dedode/util/enum_names.h"

namespace dedode::feature {

namespace {
constexpr util::EnumName<SteerMode> kSteerModeNames[] = {
    {SteerMode::kMaxSimilarity, "max-sim"}, {SteerMode::kMaxMatches, "max-matches"}, {SteerMode::kSubset, "subset"}};
}  // namespace

SteerMode ParseSteerMode(const std::string& t) { return util::ParseEnum(t, kSteerModeNames, "--steer-mode"); }
const char* SteerModeName(SteerMode m) { return util::NameOf(m, kSteerModeNames); }

void SteeredMatcherOptions::Check() const {
  matcher.Check();
  if (subset_size < 1) throw std::invalid_argument("steered matcher: subset_size must be >= 1");
  for (const at::Tensor* t : {&subset_a, &subset_b})
    if (t->defined() && (t->dim() != 1 || t->scalar_type() != at::kLong))
      throw std::invalid_argument("steered matcher: given subsets must be 1-d int64 index tensors");
}

namespace {

at::Tensor Flat(const at::Tensor& d) { return d.dim() == 3 && d.size(0) == 1 ? d.squeeze(0) : d; }

// The power of the steerer with the most mutual matches (the first on ties) and its matches.
SteeredMatches MaxMatches(const at::Tensor& a, const at::Tensor& b, const Steerer& s, const MatcherOptions& o) {
  SteeredMatches best;
  at::Tensor steered = a;
  for (int p = 0; p < s.order; ++p) {
    if (p > 0) steered = Steer(steered, s);
    Matches m = DualSoftmaxMatch(steered, b, o);
    if (best.power < 0 || m.indices.size(0) > best.matches.indices.size(0)) {
      best.matches = std::move(m);
      best.power = p;
    }
  }
  return best;
}

at::Tensor Draw(int64_t n, int size, at::Generator& gen) {
  if (size >= n) return at::arange(n, at::kLong);
  return at::randperm(n, gen, at::TensorOptions().dtype(at::kLong)).narrow(0, 0, size);
}

// The subset mode's power (a, b already flat and checked).
int SubsetPower(const at::Tensor& a, const at::Tensor& b, const Steerer& s, const SteeredMatcherOptions& o) {
  at::Generator gen = at::detail::createCPUGenerator(o.seed);
  const at::Tensor ia = o.subset_a.defined() ? o.subset_a : Draw(a.size(0), o.subset_size, gen);
  const at::Tensor ib = o.subset_b.defined() ? o.subset_b : Draw(b.size(0), o.subset_size, gen);
  if ((ia.numel() && (ia.min().item<int64_t>() < 0 || ia.max().item<int64_t>() >= a.size(0))) ||
      (ib.numel() && (ib.min().item<int64_t>() < 0 || ib.max().item<int64_t>() >= b.size(0))))
    throw std::invalid_argument("SteeredMatch: given subset indices out of range");
  return MaxMatches(a.index_select(0, ia.to(a.device())), b.index_select(0, ib.to(b.device())), s, o.matcher).power;
}

// (N, D) float copies of both description sets, checked against the options and the steerer.
std::pair<at::Tensor, at::Tensor> Checked(const at::Tensor& desc_a, const at::Tensor& desc_b, const Steerer& s,
                                          const SteeredMatcherOptions& o) {
  o.Check();
  if (!s.step.defined() || s.order < 1) throw std::invalid_argument("SteeredMatch: empty steerer");
  if (!desc_a.defined() || !desc_b.defined()) throw std::invalid_argument("SteeredMatch: missing descriptions");
  const at::Tensor a = Flat(desc_a).to(at::kFloat), b = Flat(desc_b).to(at::kFloat);
  if (a.dim() != 2 || b.dim() != 2) throw std::invalid_argument("SteeredMatch: descriptions must be (N, D)");
  if (a.size(1) != s.step.size(0) || b.size(1) != s.step.size(0))
    throw std::invalid_argument("SteeredMatch: descriptions of dimension " + std::to_string(a.size(1)) + " / " +
                                std::to_string(b.size(1)) + " for the " + std::to_string(s.step.size(0)) +
                                "-d steerer " + s.name);
  CheckFiniteDescriptions(a, "SteeredMatch: descriptions A");
  CheckFiniteDescriptions(b, "SteeredMatch: descriptions B");
  return {a, b};
}

}  // namespace

int EstimateSteerPower(const at::Tensor& desc_a, const at::Tensor& desc_b, const Steerer& s,
                       const SteeredMatcherOptions& o) {
  const auto [a, b] = Checked(desc_a, desc_b, s, o);
  return SubsetPower(a, b, s, o);
}

SteeredMatches SteeredMatch(const at::Tensor& desc_a, const at::Tensor& desc_b, const Steerer& s,
                            const SteeredMatcherOptions& o) {
  const auto [a, b] = Checked(desc_a, desc_b, s, o);
  SteeredMatches out;
  switch (o.mode) {
    case SteerMode::kMaxSimilarity: {
      // The official loop steers the (normalised) copy of the previous power.
      std::vector<at::Tensor> versions{o.matcher.normalize ? NormalizedDescriptions(a, "SteeredMatch: descriptions A")
                                                           : a};
      for (int p = 1; p < s.order; ++p) {
        at::Tensor v = Steer(versions.back(), s);
        if (o.matcher.normalize) v = NormalizedDescriptions(v, "SteeredMatch: steered descriptions A");
        versions.push_back(v);
      }
      out.matches = DualSoftmaxMatchMaxOver(versions, b, o.matcher);
      return out;
    }
    case SteerMode::kMaxMatches:
      return MaxMatches(a, b, s, o.matcher);
    case SteerMode::kSubset: {
      const int power = SubsetPower(a, b, s, o);
      out.matches = DualSoftmaxMatch(Steer(a, s, power), b, o.matcher);
      out.power = power;
      return out;
    }
  }
  return out;
}

}  // namespace dedode::feature
