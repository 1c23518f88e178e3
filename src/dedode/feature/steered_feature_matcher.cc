#include "dedode/feature/steered_feature_matcher.h"

#include <stdexcept>

namespace dedode::feature {

void SteeringOptions::Check() const {
  if (subset_size < 0) throw std::invalid_argument("--steer-subset must be >= 0 (0 = the default), got " +
                                                   std::to_string(subset_size));
}

int SteeringOptions::SubsetSizeFor(MatcherType type) const {
  if (subset_size > 0) return subset_size;
  return type == MatcherType::kLightGlue ? kLightGlueTurnSubset : SteeredMatcherOptions().subset_size;
}

std::string SteeringOptions::Summary(MatcherType type) const {
  if (type == MatcherType::kLightGlue) return "turn estimated on subsets of " + std::to_string(SubsetSizeFor(type));
  return SteerModeName(mode);
}

SteeredFeatureMatch MatchSteered(const FeatureMatcher& matcher, const ImageFeatures& a, const ImageFeatures& b,
                                 const Steerer& steerer, const SteeringOptions& options) {
  options.Check();
  SteeredMatcherOptions s;
  s.matcher = matcher.options().dual_softmax;
  s.subset_size = options.SubsetSizeFor(matcher.type());
  s.seed = options.seed;
  if (matcher.type() == MatcherType::kLightGlue) {
    s.mode = SteerMode::kSubset;  // the turn estimate
    s.Check();
    return SteeredLightGlueMatch(matcher, a, b, steerer, s);
  }
  s.mode = options.mode;
  s.Check();
  if (!a.descriptions.defined() || !b.descriptions.defined())
    throw std::invalid_argument("MatchSteered: missing descriptions");
  const c10::Device device = matcher.options().device;
  const SteeredMatches m = SteeredMatch(a.descriptions.to(device), b.descriptions.to(device), steerer, s);
  SteeredFeatureMatch out;
  out.match.matches = m.matches;
  out.power = m.power;
  return out;
}

}  // namespace dedode::feature
