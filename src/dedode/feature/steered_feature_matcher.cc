#include "dedode/feature/steered_feature_matcher.h"

#include <stdexcept>

namespace dedode::feature {

void SteeringOptions::Check() const {
  if (subset_size < 0)
    throw std::invalid_argument("--steer-subset must be >= 0 (0 = the default), got " + std::to_string(subset_size));
}

int SteeringOptions::SubsetSizeFor(MatcherType type) const {
  if (subset_size > 0) return subset_size;
  return type == MatcherType::kLightGlue ? kLightGlueTurnSubset : SteeredMatcherOptions().subset_size;
}

std::string SteeringOptions::Summary(MatcherType type) const {
  if (type == MatcherType::kLightGlue) return "turn estimated on subsets of " + std::to_string(SubsetSizeFor(type));
  return SteerModeName(mode);
}

LevelMatcher SteeredLevelMatcher(const Steerer& steerer, const MatcherOptions& matcher, c10::Device device) {
  SteeredMatcherOptions o;
  o.matcher = matcher;
  o.mode = SteerMode::kMaxSimilarity;
  return [steerer, o, device](const ImageFeatures& x, const ImageFeatures& y) {
    if (!x.descriptions.defined() || !y.descriptions.defined())
      throw std::invalid_argument("steered matching: missing descriptions");
    return SteeredMatch(x.descriptions.to(device), y.descriptions.to(device), steerer, o).matches;
  };
}

SteeredFeatureMatch MatchSteered(const FeatureMatcher& matcher, const ImageFeatures& a, const ImageFeatures& b,
                                 const Steerer& steerer, const SteeringOptions& options) {
  options.Check();
  CheckRowsAgree(a, "A");
  CheckRowsAgree(b, "B");
  if (IsPyramidPair(a, b)) {
    // The level pair first (pyramid_levels.h), estimated with steered max-sim dual-softmax so
    // that a turned pair still finds its levels; then the chosen levels as single-scale.
    SteeredFeatureMatch out;
    PyramidMatch pm = MatchPyramidLevels(
        a, b, SteeredLevelMatcher(steerer, matcher.options().dual_softmax, matcher.options().device),
        [&](const ImageFeatures& x, const ImageFeatures& y) {
          SteeredFeatureMatch level = MatchSteered(matcher, x, y, steerer, options);
          out.power = level.power;
          out.match.layers_run = level.match.layers_run;
          return level.match.matches;
        },
        matcher.options().levels);
    out.match.matches = std::move(pm.matches);
    out.match.levels = std::move(pm.levels);
    return out;
  }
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
