#include "dedode/feature/matcher.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include "dedode/io/npy.h"
#include "dedode/util/test_util.h"

namespace dedode::feature {
namespace {

struct Setting {
  double inv_temp, threshold;
  const char* file;
};

TEST(Matcher, ExactIndexPairsOfOfficialMatcher) {
  const at::Tensor a = io::ReadNpy(test::Reference("matcher_desc_A.npy"));
  const at::Tensor b = io::ReadNpy(test::Reference("matcher_desc_B.npy"));
  for (const Setting& s : {Setting{20, 0.01, "matcher_matches_invtemp20_thr0.01.npy"},
                           Setting{20, 0.1, "matcher_matches_invtemp20_thr0.1.npy"},
                           Setting{5, 0.001, "matcher_matches_invtemp5_thr0.001.npy"}}) {
    const at::Tensor ref = io::ReadNpy(test::Reference(s.file));
    for (int64_t budget : {256, 64, 1}) {  // one strip; 2 strips, S kept; 16-row strips, S recomputed
      MatcherOptions o;
      o.inv_temperature = s.inv_temp;
      o.threshold = s.threshold;
      o.memory_budget_mb = budget;
      const Matches m = DualSoftmaxMatch(a, b, o);
      ASSERT_EQ(m.indices.size(0), ref.size(0)) << s.file << " budget " << budget;
      EXPECT_TRUE(at::equal(m.indices, ref.reshape({-1, 2}))) << s.file;
      if (ref.size(0)) {
        EXPECT_GT(m.probabilities.min().item<double>(), s.threshold);
        EXPECT_LE(m.probabilities.max().item<double>(), 1.0);
      }
    }
  }
}

TEST(Matcher, AgreesWithDenseFormulaOnRandomData) {
  at::manual_seed(3);
  const at::Tensor a = at::randn({300, 16}), b = at::randn({250, 16});
  MatcherOptions o;
  o.threshold = 0.0;
  o.inv_temperature = 3;
  o.memory_budget_mb = 1;
  const Matches m = DualSoftmaxMatch(a, b, o);
  const at::Tensor an = a / a.norm(2, -1, true), bn = b / b.norm(2, -1, true);
  const at::Tensor c = at::mm(an, bn.t()) * 3;
  const at::Tensor P = c.softmax(0) * c.softmax(1);
  const at::Tensor mutual = (P == std::get<0>(P.max(1, true))).logical_and(P == std::get<0>(P.max(0, true)));
  const at::Tensor ref = mutual.nonzero();
  ASSERT_GT(ref.size(0), 20);
  EXPECT_TRUE(at::equal(m.indices, ref));
  const at::Tensor rp = P.index({ref.select(1, 0), ref.select(1, 1)});
  EXPECT_LT(test::MaxAbsDiff(m.probabilities, rp), 1e-6);
}

TEST(Matcher, BadInputsAreClearErrors) {
  const at::Tensor a = at::randn({10, 8});
  MatcherOptions o;
  try {
    DualSoftmaxMatch(a, at::randn({10, 16}), o);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("dimensions differ: 8 (A) vs 16 (B)"), std::string::npos) << e.what();
  }
  o.inv_temperature = 0;
  EXPECT_THROW(DualSoftmaxMatch(a, a, o), std::invalid_argument);
  o.inv_temperature = 20;
  o.threshold = 1.0;
  EXPECT_THROW(DualSoftmaxMatch(a, a, o), std::invalid_argument);
  o.threshold = -0.1;
  EXPECT_THROW(DualSoftmaxMatch(a, a, o), std::invalid_argument);
  o.threshold = 0.01;
  EXPECT_THROW(DualSoftmaxMatch(at::randn({2, 3, 8}), a, o), std::invalid_argument);
  const Matches empty = DualSoftmaxMatch(at::zeros({0, 8}), a, o);
  EXPECT_EQ(empty.indices.size(0), 0);
  // Self-matching recovers the identity.
  o.threshold = 0.0;
  const Matches self = DualSoftmaxMatch(a, a, o);
  EXPECT_TRUE(at::equal(self.indices.select(1, 0), self.indices.select(1, 1)));
  EXPECT_EQ(self.indices.size(0), 10);
}

}  // namespace
}  // namespace dedode::feature
