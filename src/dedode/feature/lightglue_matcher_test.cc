#include "dedode/feature/lightglue_matcher.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <fstream>

#include "dedode/io/checkpoint.h"
#include "dedode/io/npy.h"
#include "dedode/models/lightglue.h"
#include "dedode/models/state_dict.h"
#include "dedode/util/test_util.h"

namespace dedode::feature {
namespace {

// models/testdata/lightglue: the official LightGlue module (cvg/LightGlue 1fd587b) with
// random weights, made by scripts/fixtures/make_lightglue_fixture.py (see its docstring).
std::string Fixture(const std::string& name) { return test::TestData("models/testdata/lightglue/" + name); }

nlohmann::json Meta() {
  std::ifstream f(Fixture("meta.json"));
  return nlohmann::json::parse(f);
}

LightGlueInput Side(const std::string& model, int side, const nlohmann::json& entry) {
  LightGlueInput in;
  in.keypoints = io::ReadNpy(Fixture(model + "_kpts" + std::to_string(side) + ".npy"));
  in.descriptions = io::ReadNpy(Fixture(model + "_desc" + std::to_string(side) + ".npy"));
  const auto& size = entry["size" + std::to_string(side)];
  in.width = size[0].get<int64_t>();
  in.height = size[1].get<int64_t>();
  return in;
}

TEST(LightGlue, LoadsReleasedAndGlueFactoryLayouts) {
  const nlohmann::json meta = Meta();
  for (const char* name : {"small", "proj9"}) {
    const auto& e = meta["models"][name];
    models::LightGlueLoadReport report;
    const models::LightGlue net = models::LoadLightGlue(Fixture(e["weights"].get<std::string>()), &report);
    EXPECT_EQ(net->config().input_dim, e["input_dim"].get<int64_t>()) << name;
    EXPECT_EQ(net->config().descriptor_dim, e["descriptor_dim"].get<int64_t>()) << name;
    EXPECT_EQ(net->config().n_layers, e["n_layers"].get<int64_t>()) << name;
    EXPECT_EQ(net->config().num_heads, e["num_heads"].get<int64_t>()) << name;
    EXPECT_EQ(net->has_input_proj(), e["input_dim"] != e["descriptor_dim"]) << name;
    EXPECT_EQ(report.layout, e["layout"] == "released" ? "released" : "glue-factory") << name;
    EXPECT_TRUE(report.file_thresholds) << name;  // saved from the module, as released files are
    for (int64_t i = 0; i < net->config().n_layers; ++i)
      EXPECT_FLOAT_EQ(net->confidence_thresholds[i].item<float>(),
                      models::LightGlueConfidenceThreshold(i, net->config().n_layers));
  }
}

// Every setting of both fixture models: the same matches, pruning decisions and stop layer
// as the official module, matching scores within 1e-5. Run with the default budget and
// the smallest (at the fixture's ~300 points both still take one strip; the split paths
// are compared in StripsAndBlocksDoNotChangeTheResult).
TEST(LightGlue, EqualsTheOfficialModuleWithAndWithoutPruning) {
  const nlohmann::json meta = Meta();
  for (const char* name : {"small", "proj9"}) {
    const auto& e = meta["models"][name];
    const models::LightGlue net = models::LoadLightGlue(Fixture(e["weights"].get<std::string>()));
    const LightGlueInput a = Side(name, 0, e), b = Side(name, 1, e);
    for (const auto& [setting, run] : e["runs"].items()) {
      for (int64_t budget : {int64_t(512), int64_t(16)}) {
        LightGlueOptions o;
        o.depth_confidence = run["depth_confidence"].get<double>();
        o.width_confidence = run["width_confidence"].get<double>();
        o.filter_threshold = run["filter_threshold"].get<double>();
        o.memory_budget_mb = budget;
        const LightGlueMatcher matcher(net, o);
        const LightGlueResult r = matcher.Match(a, b);
        const std::string pre = std::string(name) + "_" + setting + "_";
        const std::string what = pre + "budget " + std::to_string(budget);
        EXPECT_EQ(r.stop, run["stop"].get<int64_t>()) << what;
        EXPECT_TRUE(at::equal(r.matches0, io::ReadNpy(Fixture(pre + "matches0.npy")))) << what;
        EXPECT_TRUE(at::equal(r.matches1, io::ReadNpy(Fixture(pre + "matches1.npy")))) << what;
        EXPECT_TRUE(at::equal(r.prune0, io::ReadNpy(Fixture(pre + "prune0.npy")))) << what;
        EXPECT_TRUE(at::equal(r.prune1, io::ReadNpy(Fixture(pre + "prune1.npy")))) << what;
        EXPECT_LT(test::MaxAbsDiff(r.scores0, io::ReadNpy(Fixture(pre + "matching_scores0.npy"))), 1e-5) << what;
        EXPECT_LT(test::MaxAbsDiff(r.scores1, io::ReadNpy(Fixture(pre + "matching_scores1.npy"))), 1e-5) << what;
        // Against the exact (float64) result: no further than the official float32 is + 1e-5.
        const double off = run["fp32_score_error_vs_fp64"].get<double>();
        EXPECT_LT(test::MaxAbsDiff(r.scores0, io::ReadNpy(Fixture(pre + "matching_scores0_fp64.npy"))), off + 1e-5)
            << what;
        const int64_t k = run["num_matches"].get<int64_t>();
        ASSERT_EQ(r.matches.indices.size(0), k) << what;
        ASSERT_GT(k, 0) << what;
        // The compact list: (i, matches0[i]) sorted by i, with matching_scores0[i].
        const at::Tensor i0 = r.matches.indices.select(1, 0);
        EXPECT_TRUE(at::equal(r.matches0.index_select(0, i0), r.matches.indices.select(1, 1))) << what;
        EXPECT_TRUE(at::equal(r.scores0.index_select(0, i0), r.matches.probabilities)) << what;
        EXPECT_TRUE(at::equal(std::get<0>(i0.sort()), i0)) << what;
        if (setting == "stop") {
          EXPECT_LT(r.stop, net->config().n_layers) << what;
          EXPECT_EQ(r.layers_run, r.stop) << what;
        }
        if (setting != "full") {
          EXPECT_GT((r.prune0 < r.stop).sum().item<int64_t>(), 0) << what;  // some points pruned
        }
      }
    }
  }
}

// Enough points that the smallest budget splits everything: the final assignment runs in
// 14 row strips recomputed in the second pass (3000 x 3000 x 4 bytes > half of 16 MiB) and
// attention in blocks of queries, while 4 GiB keeps one whole strip. Same matches, pruning
// and stop layer; scores equal up to float32 summation order.
TEST(LightGlue, StripsAndBlocksDoNotChangeTheResult) {
  const models::LightGlue net = models::LoadLightGlue(Fixture("small_lightglue.pth"));
  const int64_t n = 3000, dim = net->config().input_dim;
  at::manual_seed(7);
  auto side = [&](int64_t w, int64_t h) {
    LightGlueInput in;
    in.keypoints = at::rand({n, 2}) * at::tensor({float(w), float(h)});
    in.descriptions = at::randn({n, dim});
    in.descriptions = in.descriptions / in.descriptions.norm(2, 1, true);
    in.width = w;
    in.height = h;
    return in;
  };
  const LightGlueInput a = side(640, 480), b = side(512, 512);
  for (double width_confidence : {-1.0, 0.99}) {
    LightGlueOptions o;
    o.width_confidence = width_confidence;
    o.filter_threshold = 0.0;  // every mutual argmax, so that the comparison sees many matches
    o.memory_budget_mb = 4096;
    const LightGlueResult whole = LightGlueMatcher(net, o).Match(a, b);
    o.memory_budget_mb = 16;
    const LightGlueResult split = LightGlueMatcher(net, o).Match(a, b);
    const std::string what = "width_confidence " + std::to_string(width_confidence);
    ASSERT_GT(whole.matches.indices.size(0), 100) << what;
    EXPECT_EQ(split.stop, whole.stop) << what;
    EXPECT_TRUE(at::equal(split.prune0, whole.prune0)) << what;
    EXPECT_TRUE(at::equal(split.prune1, whole.prune1)) << what;
    // Near-ties may flip under a different summation order; allow a handful in 3000.
    EXPECT_LE((split.matches0 != whole.matches0).sum().item<int64_t>(), 3) << what;
    EXPECT_LT(test::MaxAbsDiff(split.scores0, whole.scores0), 1e-4) << what;
  }
}

TEST(LightGlue, ZeroKeypointsOnASideGiveZeroMatches) {
  const nlohmann::json meta = Meta();
  const auto& e = meta["models"]["small"];
  const LightGlueMatcher matcher(models::LoadLightGlue(Fixture("small_lightglue.pth")));
  LightGlueInput a = Side("small", 0, e), empty;
  empty.keypoints = at::zeros({0, 2});
  empty.descriptions = at::zeros({0, 64});
  empty.width = empty.height = 100;
  for (int side = 0; side < 2; ++side) {
    const LightGlueResult r = side ? matcher.Match(a, empty) : matcher.Match(empty, a);
    EXPECT_EQ(r.matches.indices.size(0), 0);
    EXPECT_EQ(r.layers_run, 0);
    EXPECT_EQ(r.matches0.size(0), side ? 300 : 0);
    EXPECT_TRUE((r.matches0 == -1).all().item<bool>());
  }
}

TEST(LightGlue, BadInputsGiveOneClearError) {
  const nlohmann::json meta = Meta();
  const auto& e = meta["models"]["proj9"];
  const LightGlueMatcher matcher(models::LoadLightGlue(Fixture("proj9_lightglue.pth")));
  const LightGlueInput a = Side("proj9", 0, e);
  LightGlueInput b = Side("proj9", 1, e);
  b.descriptions = b.descriptions.narrow(1, 0, 128).contiguous();  // a 128-d descriptor against input_dim 256
  test::ExpectError<std::invalid_argument>([&] { matcher.Match(a, b); },
                                           {"image 1", "128-dimensional", "256-dimensional"});
  b = Side("proj9", 1, e);
  b.keypoints = b.keypoints.narrow(0, 0, 10);
  test::ExpectError<std::invalid_argument>([&] { matcher.Match(a, b); }, {"10 keypoints but 520 descriptions"});
  b = Side("proj9", 1, e);
  b.descriptions[3][5] = NAN;
  test::ExpectError<std::invalid_argument>([&] { matcher.Match(a, b); }, {"descriptions hold NaN"});
  b = Side("proj9", 1, e);
  b.width = 0;
  test::ExpectError<std::invalid_argument>([&] { matcher.Match(a, b); }, {"image size must be positive"});
  LightGlueOptions o;
  o.filter_threshold = 1.5;
  test::ExpectError<std::invalid_argument>([&] { o.Check(); }, {"filter_threshold"});
  o = {};
  o.width_confidence = 0;
  test::ExpectError<std::invalid_argument>([&] { o.Check(); }, {"width_confidence"});
}

TEST(LightGlue, RefusesFilesThatAreNotLightGlue) {
  // A DeDoDe detector file given as LightGlue weights.
  test::ExpectError<std::runtime_error>(
      [] { models::LoadLightGlue(test::TestData("../../models/dedode_detector_S.pth")); },
      {"not a LightGlue checkpoint", "DeDoDe detector"});
  // A LightGlue state_dict with a layer missing, and one with a wrong shape.
  io::StateDict sd = io::LoadStateDict(Fixture("small_lightglue.pth"));
  io::StateDict cut = sd;
  cut.entries.erase(std::remove_if(cut.entries.begin(), cut.entries.end(),
                                   [](const auto& kv) { return kv.first.rfind("cross_attn.1.to_v.", 0) == 0; }),
                    cut.entries.end());
  test::ExpectError<std::runtime_error>([&] { models::LoadLightGlue(cut); },
                                        {"missing keys", "transformers.1.cross_attn.to_v.weight"});
  io::StateDict bad = sd;
  for (auto& [k, t] : bad.entries)
    if (k == "self_attn.2.out_proj.weight") t = at::zeros({64, 32});
  test::ExpectError<std::runtime_error>([&] { models::LoadLightGlue(bad); },
                                        {"transformers.2.self_attn.out_proj.weight", "[64, 64]"});
  // SIFT-style weights (scale and orientation in the positional encoding).
  io::StateDict sift = sd;
  for (auto& [k, t] : sift.entries)
    if (k == "posenc.Wr.weight") t = at::zeros({16, 4});
  test::ExpectError<std::runtime_error>([&] { models::LoadLightGlue(sift); }, {"scale and orientation"});
  // Amplification: 2000 layers named over layer 0's tensors (shared storage): refused before
  // the ~600 MiB module is built.
  io::StateDict many = sd;
  for (int i = 3; i < 2000; ++i)
    for (const auto& [k, t] : sd.entries)
      for (const char* part : {"self_attn.", "cross_attn."})
        if (k.rfind(std::string(part) + "0.", 0) == 0)
          many.entries.emplace_back(std::string(part) + std::to_string(i) + k.substr(std::string(part).size() + 1), t);
  test::ExpectError<std::runtime_error>([&] { models::LoadLightGlue(many); },
                                        {"2000 layers", "allocation-amplifying"});
  // Hostile bytes: the restricted loader's error, not a crash.
  const std::string dir = test::TempDir();
  std::string bytes = test::ReadBytes(Fixture("small_lightglue.pth"));
  test::WriteBytes(dir + "/cut.pth", bytes.substr(0, bytes.size() / 2));
  test::ExpectError<std::runtime_error>([&] { models::LoadLightGlue(dir + "/cut.pth"); }, {"cut.pth"});
}

}  // namespace
}  // namespace dedode::feature
