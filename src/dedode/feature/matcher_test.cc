#include "dedode/feature/matcher.h"

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <gtest/gtest.h>

#include "dedode/io/npy.h"
#include "dedode/kernels/dual_softmax.h"
#include "dedode/util/test_util.h"

namespace dedode::feature {
namespace {

struct Setting {
  double inv_temp, threshold;
  const char* file;
};

TEST(MatcherShared, ExactIndexPairsOfOfficialMatcher) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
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

TEST(Matcher, FusedKernelsEqualTensorOpsOverManyStrips) {
  // 3000 x 2037 (a tail of 5 after the 16-wide vectors) with a 4 MB budget: many strips,
  // both passes recomputed; identical matches, probabilities to float rounding.
  at::manual_seed(5);
  const at::Tensor a = at::randn({3000, 64}),
                   b = at::cat({a.narrow(0, 0, 2000) + 0.2 * at::randn({2000, 64}), at::randn({37, 64})});
  MatcherOptions o;
  o.memory_budget_mb = 4;
  const Matches fused = DualSoftmaxMatch(a, b, o);
  o.fused_kernels = false;
  const Matches plain = DualSoftmaxMatch(a, b, o);
  ASSERT_GT(plain.indices.size(0), 1000);
  EXPECT_TRUE(at::equal(fused.indices, plain.indices));
  EXPECT_LT(test::MaxAbsDiff(fused.probabilities, plain.probabilities), 1e-5);
}

TEST(DualSoftmaxKernels, StripPassesEqualTensorOpsIncludingTies) {
  if (!kernels::DualSoftmaxKernelsAvailable()) GTEST_SKIP() << "no AVX-512 here";
  at::manual_seed(6);
  const int threads = at::get_num_threads();
  at::set_num_threads(2);  // two row ranges per strip, merged in row order
  // Integer-valued similarities make ties common: first index wins along rows, the
  // earlier row along columns (also across the per-thread row ranges).
  const at::Tensor s = at::randint(0, 6, {101, 70}).to(at::kFloat);
  const at::Tensor hc = at::randint(0, 3, {70}).to(at::kFloat), hr = at::randint(0, 3, {101}).to(at::kFloat);
  at::Tensor rs = at::empty({101}), cs = at::full({70}, 2.0f);
  kernels::StripExpSums(s, 6.0f, rs, cs);
  const at::Tensor e = (s - 6).exp();
  EXPECT_LT(test::MaxAbsDiff(rs, e.sum(1)), 1e-5 * 70);
  EXPECT_LT(test::MaxAbsDiff(cs, e.sum(0) + 2), 1e-5 * 101);
  at::Tensor ra = at::empty({101}, at::kLong);
  at::Tensor cb = at::full({70}, -INFINITY), ca = at::zeros({70}, at::kLong);
  // Two strips: rows 0..49 then 50..100 (row0 = 50), as the matcher calls it.
  at::Tensor ra1 = ra.narrow(0, 0, 50), ra2 = ra.narrow(0, 50, 51);
  kernels::StripArgmax(s.narrow(0, 0, 50).contiguous(), hc, hr.narrow(0, 0, 50), 0, ra1, cb, ca);
  kernels::StripArgmax(s.narrow(0, 50, 51).contiguous(), hc, hr.narrow(0, 50, 51), 50, ra2, cb, ca);
  const at::Tensor r = s - hc.unsqueeze(0), c = s - hr.unsqueeze(1);
  EXPECT_TRUE(at::equal(ra, std::get<1>(r.max(1))));
  // First maximal row per column (torch's max may pick any tie on some builds: compute it).
  const at::Tensor cmax = std::get<0>(c.max(0));
  const at::Tensor first = (c == cmax.unsqueeze(0)).to(at::kInt).argmax(0);
  EXPECT_TRUE(at::equal(cb, cmax));
  EXPECT_TRUE(at::equal(ca, first.to(at::kLong)));
  EXPECT_THROW(kernels::StripExpSums(s.t(), 6.0f, rs, cs), std::invalid_argument);  // not contiguous
  EXPECT_THROW(kernels::StripArgmax(s, hc.narrow(0, 0, 5), hr, 0, ra, cb, ca), std::invalid_argument);
  at::set_num_threads(threads);
}

TEST(Matcher, BadInputsAreClearErrors) {
  const at::Tensor a = at::randn({10, 8});
  MatcherOptions o;
  test::ExpectError<std::invalid_argument>(
      [&] {
        DualSoftmaxMatch(a, at::randn({10, 16}), o);
      },
      {"dimensions differ: 8 (A) vs 16 (B)"});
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

// One zero row (normalised to NaN by the official x / x.norm) or one NaN / inf entry used to
// turn every softmax into NaN: zero matches and no error. A zero row now stays zero and the
// other rows match as before; a non-finite entry is refused naming its row.
TEST(Matcher, AZeroRowLeavesTheOthersAndANonFiniteRowIsRefused) {
  at::manual_seed(3);
  const at::Tensor a = at::randn({200, 32});
  const at::Tensor b = a + 0.05 * at::randn({200, 32});
  const Matches base = DualSoftmaxMatch(a, b);
  ASSERT_GT(base.indices.size(0), 150);
  at::Tensor bz = b.clone();
  bz[7].zero_();
  const Matches with_zero = DualSoftmaxMatch(a, bz);
  EXPECT_GE(with_zero.indices.size(0), base.indices.size(0) - 2);
  EXPECT_FALSE(with_zero.indices.select(1, 1).eq(7).any().item<bool>());
  for (const float bad : {NAN, INFINITY, -INFINITY}) {
    at::Tensor bn = b.clone();
    bn[123][5] = bad;
    for (const bool normalize : {true, false}) {
      MatcherOptions o;
      o.normalize = normalize;
      test::ExpectError<std::invalid_argument>([&] { DualSoftmaxMatch(a, bn, o); },
                                               {"descriptions B hold NaN or infinity (row 123 of 200)"});
      test::ExpectError<std::invalid_argument>([&] { DualSoftmaxMatch(bn, a, o); },
                                               {"descriptions A hold NaN or infinity (row 123 of 200)"});
    }
  }
  test::ExpectError<std::invalid_argument>([&] { DualSoftmaxMatch(a, b * 1e30); }, {"too large to normalise"});
}

}  // namespace
}  // namespace dedode::feature
