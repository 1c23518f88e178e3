#include "dedode/feature/feature_matcher.h"

#include <ATen/ATen.h>

#include <sstream>
#include <string>
#include <stdexcept>

#include "dedode/util/device.h"
#include "dedode/util/enum_names.h"

namespace dedode::feature {

MatcherType ParseMatcherType(const std::string& name) {
  if (name == "dual-softmax") return MatcherType::kDualSoftmax;
  if (name == "lightglue") return MatcherType::kLightGlue;
  throw std::invalid_argument("matcher must be dual-softmax or lightglue, got '" + name + "'");
}

const char* MatcherTypeName(MatcherType type) { return type == MatcherType::kLightGlue ? "lightglue" : "dual-softmax"; }

void FeatureMatcherOptions::Check() const {
  levels.Check();
  dual_softmax.Check();
  lightglue.Check();
  util::CheckDeviceAvailable(device, "matcher device");
}

FeatureMatcher::FeatureMatcher(const FeatureMatcherOptions& options) : options_(options) {
  options_.Check();
  if (options_.type != MatcherType::kDualSoftmax)
    throw std::invalid_argument("FeatureMatcher: LightGlue needs its network (the constructor taking a LightGlue)");
}

FeatureMatcher::FeatureMatcher(const FeatureMatcherOptions& options, models::LightGlue net) : options_(options) {
  options_.Check();
  if (!net) throw std::invalid_argument("FeatureMatcher: no LightGlue network (an empty models::LightGlue)");
  if (options_.type != MatcherType::kLightGlue)
    throw std::invalid_argument("FeatureMatcher: a LightGlue network was given for the dual-softmax matcher");
  lightglue_ = std::make_shared<const LightGlueMatcher>(std::move(net), options_.lightglue, options_.device);
}

void CheckRowsAgree(const ImageFeatures& f, const std::string& side) {
  const auto rows = [](const at::Tensor& t) { return t.dim() == 3 ? t.size(1) : t.dim() >= 1 ? t.size(0) : 0; };
  if (f.keypoints.defined() && f.descriptions.defined() && rows(f.keypoints) != rows(f.descriptions))
    throw std::invalid_argument("matching: image " + side + " has " + std::to_string(rows(f.keypoints)) +
                                " keypoints but " + std::to_string(rows(f.descriptions)) + " descriptions");
}

FeatureMatch FeatureMatcher::Match(const ImageFeatures& a, const ImageFeatures& b) const {
  if (!a.descriptions.defined() || !b.descriptions.defined())
    throw std::invalid_argument("matching needs descriptions of both images");
  CheckRowsAgree(a, "A");
  CheckRowsAgree(b, "B");
  if (IsPyramidPair(a, b)) {
    FeatureMatch out;
    PyramidMatch pm = MatchPyramidLevels(
        a, b, DualSoftmaxLevelMatcher(options_.dual_softmax, options_.device),
        [&](const ImageFeatures& x, const ImageFeatures& y) {
          FeatureMatch level = Match(x, y);  // single-scale rows
          out.layers_run = level.layers_run;
          return level.matches;
        },
        options_.levels);
    out.matches = std::move(pm.matches);
    out.levels = std::move(pm.levels);
    return out;
  }
  FeatureMatch out;
  if (options_.type == MatcherType::kDualSoftmax) {
    out.matches =
        DualSoftmaxMatch(a.descriptions.to(options_.device), b.descriptions.to(options_.device), options_.dual_softmax);
    return out;
  }
  auto input = [](const ImageFeatures& f) {
    LightGlueInput in;
    in.keypoints = f.keypoints;
    in.descriptions = f.descriptions;
    in.width = f.width;
    in.height = f.height;
    return in;
  };
  const LightGlueResult r = lightglue_->Match(input(a), input(b));
  out.matches = r.matches;
  out.layers_run = r.layers_run;
  return out;
}

std::string FeatureMatcher::Summary() const {
  std::ostringstream s;
  if (options_.type == MatcherType::kDualSoftmax) {
    const MatcherOptions& o = options_.dual_softmax;
    s << "dual-softmax (inv_temp " << o.inv_temperature << ", threshold " << o.threshold
      << (o.normalize ? "" : ", not normalised") << ")";
  } else {
    const LightGlueOptions& o = options_.lightglue;
    s << lightglue_->Summary() << ", filter_threshold " << o.filter_threshold << ", depth_confidence "
      << o.depth_confidence << ", width_confidence " << o.width_confidence;
  }
  return s.str();
}

}  // namespace dedode::feature
