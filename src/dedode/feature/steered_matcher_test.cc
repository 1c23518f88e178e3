#include "dedode/feature/steered_matcher.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <string>

#include "dedode/io/npy.h"
#include "dedode/models/weights.h"
#include "dedode/util/test_util.h"

namespace dedode::feature {
namespace {

// The official rotation-steerer code's outputs (scripts/fixtures/make_steerer_fixture.py).
at::Tensor Fixture(const std::string& name) {
  return io::ReadNpy(test::TestData("feature/testdata/steerers/" + name + ".npy"));
}

// Matches as (i, j) rows sorted by i, for comparison with the official nonzero() order.
at::Tensor Sorted(const at::Tensor& m) {
  if (m.size(0) == 0) return m;
  const at::Tensor order = std::get<1>(m.select(1, 0).sort());
  return m.index_select(0, order);
}

TEST(Steerer, ClosedFormGeneratorsEqualTheOfficialOnes) {
  const at::Tensor c4 = C4PermGenerator(64);
  EXPECT_TRUE(at::equal(c4, Fixture("c4_step")));
  // exp(2 pi / 8 * G) in closed form vs torch.matrix_exp in float32.
  EXPECT_LT(test::MaxAbsDiff(MakeSteerer("SO2", 64).step, Fixture("so2_step")), 2e-6);
  EXPECT_EQ(MakeSteerer("SO2:12", 64).order, 12);
  // Steering is linear and C4 has order 4: four steps are the identity.
  const at::Tensor a = Fixture("A");
  const Steerer s = MakeSteerer("C4", 64);
  EXPECT_TRUE(at::equal(Steer(a, s, 3), Fixture("c4_steered_3")));
  EXPECT_TRUE(at::equal(Steer(a, s, 4), a));
  // SO2 steers are rotations: norms are kept.
  const at::Tensor r = Steer(a, MakeSteerer("SO2:8", 64), 5);
  EXPECT_LT(test::MaxAbsDiff(r.norm(2, 1), a.norm(2, 1)), 1e-4);
  test::ExpectError<std::invalid_argument>([] { MakeSteerer("C4", 62); }, {"multiple of 4"});
  test::ExpectError<std::invalid_argument>([] { MakeSteerer("SO3", 64); }, {"SO3", "not C4, SO2"});
  test::ExpectError<std::invalid_argument>([] { MakeSteerer("SO2:0", 64); }, {"order"});
  EXPECT_EQ(DefaultSteererSpec("B-C4"), "C4");
  EXPECT_EQ(DefaultSteererSpec("/w/B_SO2_Spread_descriptor_setting_C.pth"), "SO2:8");
  EXPECT_EQ(DefaultSteererSpec("dedode_descriptor_B.pth"), "");
  // The bundled S is SO2-steerable (trained with SO2 Spread): by alias and by its file; an
  // other file of the same name is not assumed to be.
  EXPECT_EQ(DefaultSteererSpec("S"), "SO2:8");
  const std::string bundled = models::FindBundledModel(models::kBundledDescriptor);
  ASSERT_FALSE(bundled.empty());
  EXPECT_EQ(DefaultSteererSpec(bundled), "SO2:8");
  EXPECT_EQ(DefaultSteererSpec("/nonexistent/dedode_descriptor_S.pth"), "");
  // Its upright variant is not steerable.
  EXPECT_EQ(DefaultSteererSpec("S-upright"), "");
  EXPECT_EQ(DefaultSteererSpec(models::FindBundledModel(models::kBundledUprightDescriptor)), "");
  // What extract records in features.h5: known steerable, known upright, unknown.
  EXPECT_EQ(KnownSteererSpec(bundled), std::optional<std::string>("SO2:8"));
  EXPECT_EQ(KnownSteererSpec("B-C4"), std::optional<std::string>("C4"));
  EXPECT_EQ(KnownSteererSpec(models::FindBundledModel(models::kBundledUprightDescriptor)),
            std::optional<std::string>(""));
  EXPECT_EQ(KnownSteererSpec("/w/dedode_descriptor_G.pth"), std::optional<std::string>(""));
  EXPECT_EQ(KnownSteererSpec("/w/my_descriptor.pth"), std::nullopt);
  // What match-pairs accepts from a file's record: built-in steerers only.
  for (const char* ok : {"C4", "C4:4", "SO2", "SO2:8", "SO2:360"}) EXPECT_TRUE(IsBuiltInSteererSpec(ok)) << ok;
  for (const char* bad : {"", "C4:8", "SO2:0", "SO2:361", "SO2:", "SO2:x", "so2", "/w/steerer.pth", "none"})
    EXPECT_FALSE(IsBuiltInSteererSpec(bad)) << bad;
}

TEST(Steerer, FilesThroughTheRestrictedLoader) {
  const std::string dir = test::TempDir();
  // A one-step matrix and a skew-symmetric Lie generator, saved as torch.save(tensor) does.
  const std::string save =
      "/usr/bin/python3 -c \"import torch, sys; sys.path.insert(0, '');"
      "g = torch.block_diag(*[torch.tensor([[0., 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [1, 0, 0, 0]])] * 16);"
      "torch.save(g, '" +
      dir +
      "/c4.pth');"
      "l = torch.block_diag(torch.zeros(16, 16), *[torch.tensor([[0., j], [-j, 0]]) for j in range(1, 7) for _ in "
      "range(4)]);"
      "torch.save(l, '" +
      dir + "/so2.pth'); torch.save({'x': g}, '" + dir + "/dict.pth')\"";
  DEDODE_REQUIRE_PYTHON("torch");
  ASSERT_EQ(test::RunCommand(save), 0);
  const Steerer c4 = MakeSteerer(dir + "/c4.pth", 64);
  EXPECT_EQ(c4.order, 4);
  EXPECT_TRUE(at::equal(c4.step, C4PermGenerator(64)));
  const Steerer so2 = MakeSteerer(dir + "/so2.pth:8", 64);
  EXPECT_EQ(so2.order, 8);
  EXPECT_LT(test::MaxAbsDiff(so2.step, Fixture("so2_step")), 2e-6);
  test::ExpectError<std::runtime_error>([&] { MakeSteerer(dir + "/c4.pth", 128); }, {"c4.pth", "expected 128x128"});
  test::ExpectError<std::runtime_error>([&] { MakeSteerer(dir + "/dict.pth", 64); },
                                        {"dict.pth", "expected a torch-saved tensor"});
}

TEST(SteeredMatcher, MatchesEqualTheOfficialMatchers) {
  const at::Tensor a = Fixture("A");
  for (const std::string name : {"c4", "so2"}) {
    SCOPED_TRACE(name);
    const Steerer s = MakeSteerer(name == "c4" ? "C4" : "SO2:8", 64);
    const at::Tensor b = Fixture(name + "_B");
    SteeredMatcherOptions o;  // normalize, inv_temp 20, threshold 0.01 as in the fixture
    o.mode = SteerMode::kMaxSimilarity;
    const SteeredMatches ms = SteeredMatch(a, b, s, o);
    EXPECT_TRUE(at::equal(Sorted(ms.matches.indices), Sorted(Fixture(name + "_maxsim"))));
    o.mode = SteerMode::kMaxMatches;
    const SteeredMatches mm = SteeredMatch(a, b, s, o);
    EXPECT_EQ(mm.power, Fixture(name + "_maxmatches_power").item<int64_t>());
    EXPECT_TRUE(at::equal(Sorted(mm.matches.indices), Sorted(Fixture(name + "_maxmatches"))));
    o.mode = SteerMode::kSubset;
    o.subset_a = Fixture(name + "_subset_a");
    o.subset_b = Fixture(name + "_subset_b");
    const SteeredMatches sub = SteeredMatch(a, b, s, o);
    EXPECT_TRUE(at::equal(Sorted(sub.matches.indices), Sorted(Fixture(name + "_subset"))));
    // Bounded memory: a tiny budget recomputes the strips and gives the same matches.
    o.mode = SteerMode::kMaxSimilarity;
    o.matcher.memory_budget_mb = 1;
    o.matcher.fused_kernels = false;
    EXPECT_TRUE(at::equal(SteeredMatch(a, b, s, o).matches.indices, ms.matches.indices));
  }
  // A wrong dimension is refused.
  test::ExpectError<std::invalid_argument>([&] { SteeredMatch(a, a.narrow(1, 0, 32), MakeSteerer("C4", 64)); },
                                           {"dimension"});
  // So is a NaN, in every mode (it would empty the match without an error).
  at::Tensor bad = a.clone();
  bad[2][0] = NAN;
  for (const SteerMode mode : {SteerMode::kMaxSimilarity, SteerMode::kMaxMatches, SteerMode::kSubset}) {
    SteeredMatcherOptions o;
    o.mode = mode;
    test::ExpectError<std::invalid_argument>([&] { SteeredMatch(a, bad, MakeSteerer("C4", 64), o); },
                                             {"descriptions B hold NaN or infinity (row 2"});
  }
  EXPECT_EQ(ParseSteerMode("subset"), SteerMode::kSubset);
  test::ExpectError<std::invalid_argument>([] { ParseSteerMode("best"); }, {"--steer-mode"});
}

}  // namespace
}  // namespace dedode::feature
