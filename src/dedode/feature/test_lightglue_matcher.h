// Tests only: a tiny random LightGlue behind a FeatureMatcher (1 layer, 2 heads, width =
// the descriptions' dimension), for tests of the steered matchers.
#pragma once

#include "dedode/feature/feature_matcher.h"
#include "dedode/models/lightglue.h"

namespace dedode::test {

inline feature::FeatureMatcher TinyLightGlueMatcher(int dim, double filter_threshold = 0.1) {
  models::LightGlueConfig c;
  c.input_dim = dim;
  c.descriptor_dim = dim;
  c.n_layers = 1;
  c.num_heads = 2;
  feature::FeatureMatcherOptions o;
  o.type = feature::MatcherType::kLightGlue;
  o.lightglue.filter_threshold = filter_threshold;
  return feature::FeatureMatcher(o, models::LightGlue(c));
}

}  // namespace dedode::test
