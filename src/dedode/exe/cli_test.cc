// End-to-end tests of the `dedode` binary.
#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include <cctype>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <vector>

#include "dedode/io/checkpoint.h"
#include "dedode/io/npy.h"
#include "dedode/models/descriptor.h"
#include "dedode/models/lightglue.h"
#include "dedode/models/state_dict.h"
#include "dedode/io/prior_detections.h"
#include "dedode/train/trainer.h"
#include "dedode/test_paths.h"
#include "dedode/util/test_signals.h"
#include "dedode/util/test_util.h"

namespace dedode {
namespace {

std::string Cli() { return test::CliPath(); }

TEST(Cli, HelpForEverySubcommand) {
  for (const char* sub : {"", "info", "detect", "match", "prep-detections", "train detector", "train descriptor"}) {
    std::string out;
    const int rc = test::RunCommand(Cli() + " " + sub + " -h", &out);
    EXPECT_EQ(rc, 0) << sub << ": " << out;
    EXPECT_NE(out.find("Usage"), std::string::npos) << out;
  }
  std::string out;
  test::RunCommand(Cli() + " match -h", &out);
  // Defaults are shown.
  EXPECT_NE(out.find("auto (L if its file is found, else S)"), std::string::npos) << out;
  EXPECT_NE(out.find("TEXT=auto"), std::string::npos) << out;
  EXPECT_NE(out.find("784x784"), std::string::npos) << out;
  EXPECT_NE(out.find("10000"), std::string::npos) << out;
  EXPECT_NE(out.find("--threads"), std::string::npos) << out;
  EXPECT_NE(test::RunCommand(Cli() + " bogus"), 0);
  EXPECT_NE(test::RunCommand(Cli()), 0);
}

TEST(CliShared, InfoPrintsKeysAndFailsOnBadFiles) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  std::string out;
  ASSERT_EQ(test::RunCommand(Cli() + " info " + test::Reference("descriptor_B_random.pth"), &out), 0) << out;
  EXPECT_NE(out.find("kind: descriptor_B"), std::string::npos) << out;
  EXPECT_NE(out.find("decoder.layers.8.hidden_blocks.4.0.weight"), std::string::npos);
  const std::string dir = test::TempDir();
  test::WriteBytes(dir + "/bad.pth", "garbage");
  EXPECT_EQ(test::RunCommand(Cli() + " info " + dir + "/bad.pth", &out), 1);
  EXPECT_NE(out.find("not a valid zip archive"), std::string::npos) << out;
  EXPECT_NE(out.find("bad.pth"), std::string::npos) << out;
}

TEST(CliShared, MissingOfficialWeightsNameTheUrl) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  std::string out;
  const int rc = test::RunCommand("DEDODE_WEIGHTS_DIR=/nonexistent HOME=/nonexistent " + Cli() + " detect " +
                                      test::Reference("im_A.jpg") + " --detector dedode_detector_L_v2.pth",
                                  &out);
  EXPECT_EQ(rc, 1);
  EXPECT_NE(out.find("https://github.com/Parskatt/DeDoDe/releases/download/v2/dedode_detector_L_v2.pth"),
            std::string::npos)
      << out;
  EXPECT_NE(out.find("/nonexistent/dedode_detector_L_v2.pth"), std::string::npos) << out;
}

// The zoom benchmark and the pyramid flags (feature/pyramid_levels.h).
TEST(CliShared, ZoomBenchmarkAndPyramidMatch) {
  DEDODE_REQUIRE_SHARED("datasets/photos/heldout/kodak");
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  std::string out;
  const std::string eval = Cli() + " eval homography --synthetic-from " +
                           test::Shared("datasets/photos/heldout/kodak") +
                           " --num-pairs 4 --zoom --zoom-bins 2 --size 128x128 -n 300 --methods dedode --matcher "
                           "dual-softmax --scales 1,0.5";
  ASSERT_EQ(test::RunCommand(eval, &out), 0) << out;
  EXPECT_NE(out.find("| zoom (in or out) | pairs |"), std::string::npos) << out;
  EXPECT_NE(out.find("| 1.00-2.00x |"), std::string::npos) << out;
  EXPECT_NE(out.find("| 2.00-4.00x |"), std::string::npos) << out;
  EXPECT_NE(test::RunCommand(eval + " --full-rotations", &out), 0);
  EXPECT_NE(out.find("separate benchmarks"), std::string::npos) << out;
  const std::string m = Cli() + " match " + test::Reference("im_A.jpg") + " " + test::Reference("im_B.jpg") +
                        " --size 128x128 -n 300 --matcher dual-softmax --steerer none";
  ASSERT_EQ(test::RunCommand(m + " --scales 1,0.71,0.5", &out), 0) << out;
  EXPECT_NE(out.find("keypoints: 900 (A), 900 (B)"), std::string::npos) << out;
  EXPECT_NE(out.find("pyramid levels matched: A x"), std::string::npos) << out;
  for (const std::string bad : {"1,,0.5", "1,x", "", "1,0.5,", "1,1"}) {
    EXPECT_NE(test::RunCommand(m + " --scales '" + bad + "'", &out), 0) << bad;
    EXPECT_NE(out.find("scales"), std::string::npos) << bad << ": " << out;
  }
}

TEST(CliShared, DetectWritesJsonAndNpy) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  const std::string dir = test::TempDir();
  // Weights found through $DEDODE_WEIGHTS_DIR by file name.
  const std::string wdir = std::filesystem::path(test::Reference("detector_L_random.pth")).parent_path();
  std::string out;
  const std::string base = "DEDODE_WEIGHTS_DIR=" + wdir + " " + Cli() + " detect " + test::Reference("im_A.jpg") +
                           " --detector detector_L_random.pth --size 160x128 -n 300 --threads 2";
  ASSERT_EQ(test::RunCommand(base + " -o " + dir + "/k.json", &out), 0) << out;
  nlohmann::json j = nlohmann::json::parse(test::ReadBytes(dir + "/k.json"));
  EXPECT_EQ(j["num_keypoints"], 300);
  EXPECT_EQ(j["keypoints"].size(), 300u);
  const cv::Mat im = cv::imread(test::Reference("im_A.jpg"));
  EXPECT_EQ(j["width"], im.cols);
  EXPECT_EQ(j["height"], im.rows);
  for (const auto& p : j["keypoints"]) {  // in original pixels, inside the image
    EXPECT_GT(p[0].get<double>(), 0);
    EXPECT_LT(p[0].get<double>(), im.cols);
    EXPECT_LT(p[1].get<double>(), im.rows);
  }
  ASSERT_EQ(test::RunCommand(base + " -o " + dir + "/k.npy --descriptor " + test::Reference("descriptor_B_random.pth") +
                                 " --descriptions-out " + dir + "/d.npy",
                             &out),
            0)
      << out;
  const at::Tensor k = io::ReadNpy(dir + "/k.npy");
  EXPECT_EQ(k.sizes(), (std::vector<int64_t>{300, 3}));
  EXPECT_EQ(io::ReadNpy(dir + "/d.npy").sizes(), (std::vector<int64_t>{300, 256}));
  // Same keypoints in both outputs.
  EXPECT_NEAR(k[0][0].item<double>(), j["keypoints"][0][0].get<double>(), 1e-3);
  // Bad options: clear errors, non-zero exit.
  EXPECT_EQ(test::RunCommand(base + " -n 0", &out), 1);
  EXPECT_NE(out.find("num_keypoints must be positive"), std::string::npos) << out;
  EXPECT_EQ(test::RunCommand(base + " -n 30000", &out), 1);
  EXPECT_NE(out.find("exceeds the 20480 pixels"), std::string::npos) << out;
  EXPECT_EQ(test::RunCommand(base + " --size 12", &out), 1);
  EXPECT_NE(out.find("WxH"), std::string::npos) << out;
  // Dense outputs: the score map (.npy at the inference size, or a heat map over the photo)
  // and the description grid; its pixel under the top keypoint holds that keypoint's description.
  ASSERT_EQ(test::RunCommand(base + " -o " + dir + "/k.npy --descriptor " + test::Reference("descriptor_B_random.pth") +
                                 " --descriptions-out " + dir + "/d.npy --score-map-out " + dir + "/s.npy --grid-out " +
                                 dir + "/g.npy",
                             &out),
            0)
      << out;
  const at::Tensor s = io::ReadNpy(dir + "/s.npy"), g = io::ReadNpy(dir + "/g.npy");
  ASSERT_EQ(s.sizes(), (std::vector<int64_t>{128, 160}));
  ASSERT_EQ(g.sizes(), (std::vector<int64_t>{256, 128, 160}));
  EXPECT_NEAR(s.sum().item<double>(), 1.0, 1e-4);
  const int64_t col = int64_t(k[0][0].item<double>() * 160 / im.cols),
                row = int64_t(k[0][1].item<double>() * 128 / im.rows);
  EXPECT_GT(s[row][col].item<double>(), 10.0 / (128 * 160));  // the best keypoint sits on a peak
  EXPECT_LT(test::MaxAbsDiff(g.select(1, row).select(1, col), io::ReadNpy(dir + "/d.npy")[0]), 1e-3);
  ASSERT_EQ(test::RunCommand(base + " --score-map-out " + dir + "/heat.png --score-map-opacity 0.5", &out), 0) << out;
  const cv::Mat heat = cv::imread(dir + "/heat.png");
  EXPECT_EQ(heat.size(), im.size());
  EXPECT_EQ(test::RunCommand(base + " --grid-out " + dir + "/g2.npy", &out), 1);
  EXPECT_NE(out.find("--grid-out needs --descriptor"), std::string::npos) << out;
  EXPECT_EQ(test::RunCommand(base + " --score-map-out " + dir + "/s.txt", &out), 1);
  EXPECT_NE(out.find("must end in .npy, .png or .jpg"), std::string::npos) << out;
  EXPECT_EQ(test::RunCommand(base + " --score-map-out " + dir + "/h.png --score-map-opacity 2", &out), 1);
  EXPECT_NE(out.find("opacity must be in (0, 1]"), std::string::npos) << out;
}

TEST(CliShared, MatchEndToEndWritesPicture) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  const std::string dir = test::TempDir();
  std::string out;
  const std::string cmd = Cli() + " match " + test::Reference("im_A.jpg") + " " + test::Reference("im_B.jpg") +
                          " --detector " + test::Reference("detector_L_random.pth") + " --descriptor " +
                          test::Reference("descriptor_B_random.pth") + " --size 320x256 -n 1024 --threshold 0 -o " +
                          dir + "/m.json --viz " + dir + "/m.png";
  ASSERT_EQ(test::RunCommand(cmd, &out), 0) << out;
  EXPECT_NE(out.find("matches: "), std::string::npos) << out;
  EXPECT_NE(out.find("time [ms]"), std::string::npos) << out;
  nlohmann::json j = nlohmann::json::parse(test::ReadBytes(dir + "/m.json"));
  EXPECT_GT(j["num_matches"].get<int>(), 0);  // threshold 0: mutual nearest neighbours exist
  EXPECT_EQ(j["matches"].size(), j["indices"].size());
  const cv::Mat viz = cv::imread(dir + "/m.png");
  ASSERT_FALSE(viz.empty());
  EXPECT_EQ(viz.rows, 600);
  EXPECT_GT(viz.cols, 600);
  // Wrong checkpoint kind for the detector.
  EXPECT_EQ(test::RunCommand(Cli() + " match " + test::Reference("im_A.jpg") + " " + test::Reference("im_B.jpg") +
                                 " --detector " + test::Reference("descriptor_B_random.pth") + " --descriptor " +
                                 test::Reference("descriptor_B_random.pth"),
                             &out),
            1);
  EXPECT_NE(out.find("not a DeDoDe detector"), std::string::npos) << out;
}

// --matcher lightglue end to end with the bundled S (128-d) and a random LightGlue made
// for 128-d inputs; the dimension check against 64-d weights; flag conflicts.
TEST(CliShared, MatchWithLightGlue) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  const std::string dir = test::TempDir();
  models::LightGlueConfig c;
  c.input_dim = 128;
  c.descriptor_dim = 64;
  c.n_layers = 3;
  c.num_heads = 2;
  at::manual_seed(5);
  const models::LightGlue net(c);
  io::StateDict sd = models::ModuleStateDict(*net);
  io::SaveStateDict(sd, dir + "/lg128.pth");
  const std::string images = " " + test::Reference("im_A.jpg") + " " + test::Reference("im_B.jpg") +
                             " --detector S --descriptor S --size 320x256 -n 512";
  std::string out;
  ASSERT_EQ(test::RunCommand(Cli() + " match" + images + " --matcher lightglue --lightglue " + dir +
                                 "/lg128.pth --threshold 0 --steerer none -o " + dir + "/m.json",
                             &out),
            0)
      << out;
  EXPECT_NE(out.find("matcher: LightGlue 3 layers, d 64, 2 heads, input 128"), std::string::npos) << out;
  const nlohmann::json j = nlohmann::json::parse(test::ReadBytes(dir + "/m.json"));
  EXPECT_EQ(j["matcher"], "lightglue");
  EXPECT_GE(j["layers_run"].get<int>(), 1);
  EXPECT_LE(j["layers_run"].get<int>(), 3);
  EXPECT_GT(j["num_matches"].get<int>(), 0);  // threshold 0: every mutual argmax
  // 64-d weights against the 128-d S descriptions: both dimensions named.
  EXPECT_EQ(test::RunCommand(Cli() + " match" + images + " --matcher lightglue --lightglue " +
                                 test::TestData("models/testdata/lightglue/small_lightglue.pth"),
                             &out),
            1);
  EXPECT_NE(out.find("128-dimensional but these LightGlue weights take 64-dimensional"), std::string::npos) << out;
  // No LightGlue is known for a descriptor file of another name: auto says so.
  std::filesystem::copy_file(std::string(DEDODE_SOURCE_DIR) + "/models/dedode_descriptor_S.pth",
                             dir + "/my_descriptor.pth");
  EXPECT_EQ(test::RunCommand(Cli() + " match " + test::Reference("im_A.jpg") + " " + test::Reference("im_B.jpg") +
                                 " --detector S --descriptor " + dir +
                                 "/my_descriptor.pth --size 320x256 -n 512 --matcher lightglue",
                             &out),
            1);
  EXPECT_NE(out.find("no LightGlue weights are known for descriptor"), std::string::npos) << out;
  // kornia's dedodeb is an official file: its URL when it is missing.
  EXPECT_EQ(test::RunCommand("DEDODE_WEIGHTS_DIR=/nonexistent HOME=/nonexistent " + Cli() + " match" + images +
                                 " --matcher lightglue --lightglue dedodeb",
                             &out),
            1);
  EXPECT_NE(out.find("huggingface.co/kornia/lightglue/resolve/main/dedodeb_lightglue.pth"), std::string::npos) << out;
  // The bundled LightGlue-S by alias; a detector file as LightGlue weights; a bad matcher name.
  ASSERT_EQ(test::RunCommand(Cli() + " match" + images + " --matcher lightglue --lightglue S", &out), 0) << out;
  EXPECT_NE(out.find("matcher: LightGlue 6 layers, d 128, 4 heads, input 128"), std::string::npos) << out;
  EXPECT_EQ(test::RunCommand(Cli() + " match" + images + " --matcher lightglue --lightglue " +
                                 test::Reference("detector_L_random.pth"),
                             &out),
            1);
  EXPECT_NE(out.find("not a LightGlue checkpoint"), std::string::npos) << out;
  EXPECT_EQ(test::RunCommand(Cli() + " match" + images + " --matcher superglue", &out), 1);
  EXPECT_NE(out.find("matcher must be dual-softmax or lightglue"), std::string::npos) << out;
}

// --matcher auto (the default): LightGlue where weights for the descriptor exist (the
// bundled S's own file in the bundled models folder), dual-softmax otherwise; either runs
// with S's own steerer (SO2:8) unless --steerer says otherwise.
TEST(CliShared, MatcherAutoPicksTheBundledLightGlue) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  namespace fs = std::filesystem;
  const std::string dir = test::TempDir();
  for (const char* f : {"dedode_detector_S.pth", "dedode_descriptor_S.pth"})
    fs::copy_file(std::string(DEDODE_SOURCE_DIR) + "/models/" + f, dir + "/" + f);
  const std::string cmd = Cli() + " match " + test::Reference("im_A.jpg") + " " + test::Reference("im_B.jpg") +
                          " --detector S --descriptor S --size 256x256 -n 256";
  std::string out;
  // A descriptor without LightGlue weights (S's file under another name: neither its
  // LightGlue nor its steerer is assumed): dual-softmax, unsteered.
  fs::copy_file(std::string(DEDODE_SOURCE_DIR) + "/models/dedode_descriptor_S.pth", dir + "/my_descriptor.pth");
  const std::string own = Cli() + " match " + test::Reference("im_A.jpg") + " " + test::Reference("im_B.jpg") +
                          " --detector S --descriptor " + dir + "/my_descriptor.pth --size 256x256 -n 256";
  ASSERT_EQ(test::RunCommand(own, &out), 0) << out;
  EXPECT_NE(out.find("matcher: dual-softmax"), std::string::npos) << out;
  EXPECT_EQ(out.find("steerer:"), std::string::npos) << out;
  // S with dual-softmax: steered by S's own steerer (SO2, order 8).
  ASSERT_EQ(test::RunCommand("DEDODE_MODELS_DIR=" + dir + " " + cmd + " --matcher dual-softmax", &out), 0) << out;
  EXPECT_NE(out.find("steerer: SO2:8 (order 8), max-sim"), std::string::npos) << out;
  // S's LightGlue in the first bundled folder ($DEDODE_MODELS_DIR) is the one auto picks.
  models::LightGlueConfig c;
  c.input_dim = 128;
  c.descriptor_dim = 32;
  c.n_layers = 2;
  c.num_heads = 2;
  io::SaveStateDict(models::ModuleStateDict(*models::LightGlue(c)), dir + "/dedode_lightglue_S.pth");
  ASSERT_EQ(test::RunCommand("DEDODE_MODELS_DIR=" + dir + " " + cmd + " -o " + dir + "/m.json", &out), 0) << out;
  EXPECT_NE(out.find("matcher: LightGlue 2 layers, d 32"), std::string::npos) << out;
  EXPECT_NE(out.find("steerer: SO2:8 (order 8), turn estimated on subsets of 4000: A turned by"), std::string::npos)
      << out;
  std::ifstream js(dir + "/m.json");
  const nlohmann::json j = nlohmann::json::parse(js);
  EXPECT_EQ(j["matcher"], "lightglue (steered)");
  EXPECT_EQ(j["steerer"], "SO2:8");
  EXPECT_GE(j["steer_power"].get<int>(), 0);
  EXPECT_LT(j["steer_power"].get<int>(), 8);
  ASSERT_EQ(test::RunCommand("DEDODE_MODELS_DIR=" + dir + " " + cmd + " --steerer C4", &out), 0) << out;
  EXPECT_NE(out.find("steerer: C4 (order 4), turn estimated"), std::string::npos) << out;
  EXPECT_NE(out.find("matcher: LightGlue 2 layers"), std::string::npos) << out;
  ASSERT_EQ(test::RunCommand("DEDODE_MODELS_DIR=" + dir + " " + cmd + " --steerer none", &out), 0) << out;
  EXPECT_NE(out.find("matcher: LightGlue 2 layers"), std::string::npos) << out;
  EXPECT_EQ(out.find("steerer:"), std::string::npos) << out;
  ASSERT_EQ(test::RunCommand("DEDODE_MODELS_DIR=" + dir + " " + cmd + " --matcher dual-softmax", &out), 0) << out;
  EXPECT_NE(out.find("steerer: SO2:8"), std::string::npos) << out;
}

// SIGTERM mid `eval megadepth1500`: the pair in flight is finished, the partial table is
// shown (not written to -o), exit 143; the rerun takes the stopped run's images from the
// feature cache. SIGINT mid `eval homography`: exit 130, nothing written.
TEST(CliShared, EvalStopsAfterThePairInFlightAndResumesFromTheCache) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train");
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  const std::string dir = test::TempDir();
  std::string out;
  ASSERT_EQ(test::RunCommand(Cli() + " synth --out " + dir + "/md --textures " + test::Shared("datasets/photos/train") +
                                 " --num-images 6 --size 320x240 --seed 4",
                             &out),
            0)
      << out;
  {
    std::ifstream pairs(dir + "/md/pairs_calibrated.txt");
    int lines = 0;
    for (std::string l; std::getline(pairs, l);) lines += !l.empty();
    ASSERT_GE(lines, 3) << "the stop must land before the last pair";
  }
  const std::string eval = Cli() + " eval megadepth1500 --data-root " + dir + "/md --pairs " + dir +
                           "/md/pairs_calibrated.txt --detector " + test::Reference("detector_L_random.pth") +
                           " --descriptor " + test::Reference("descriptor_B_random.pth") +
                           " --size 320x240 -n 1000 --threshold 0 --cache-dir " + dir + "/cache -o " + dir + "/r.json";
  const int status = test::SignalAfter(eval, dir + "/first.log", SIGTERM, "AUC@5", std::chrono::milliseconds(0));
  const std::string first = test::ReadBytes(dir + "/first.log");
  ASSERT_TRUE(WIFEXITED(status)) << first;
  ASSERT_EQ(WEXITSTATUS(status), 143) << first;
  const size_t at = first.find("eval: stopped by SIGTERM after ");
  ASSERT_NE(at, std::string::npos) << first;
  int done = 0, listed = 0;
  ASSERT_EQ(std::sscanf(first.c_str() + at, "eval: stopped by SIGTERM after %d of %d pairs", &done, &listed), 2);
  EXPECT_GE(done, 1);
  EXPECT_LT(done, listed);
  EXPECT_NE(first.find(std::to_string(done) + " of " + std::to_string(listed) + " (stopped)"), std::string::npos)
      << first;  // the partial table says so
  EXPECT_NE(first.find("run the same command again to resume"), std::string::npos) << first;
  EXPECT_FALSE(std::filesystem::exists(dir + "/r.json"));
  EXPECT_EQ(test::CountTemporaryFiles(dir + "/cache"), 0);
  ASSERT_EQ(test::RunCommand(eval, &out), 0) << out;
  const nlohmann::json j = nlohmann::json::parse(test::ReadBytes(dir + "/r.json"));
  EXPECT_EQ(j["num_pairs"].get<int>(), listed);
  EXPECT_FALSE(j["stopped"].get<bool>());
  EXPECT_GE(j["images_cached"].get<int>(), 2) << out;  // at least the first pair's two images

  const std::string homography =
      Cli() + " eval homography --methods dedode --synthetic-from " + test::Shared("datasets/photos/train") +
      " --num-pairs 40 --detector " + test::Reference("detector_L_random.pth") + " --descriptor " +
      test::Reference("descriptor_B_random.pth") + " --size 320x240 -n 1000 -o " + dir + "/h.json";
  const int hstatus =
      test::SignalAfter(homography, dir + "/h.log", SIGINT, "running DeDoDe", std::chrono::milliseconds(1500));
  const std::string hlog = test::ReadBytes(dir + "/h.log");
  ASSERT_TRUE(WIFEXITED(hstatus)) << hlog;
  EXPECT_EQ(WEXITSTATUS(hstatus), 130) << hlog;
  EXPECT_NE(hlog.find("eval: stopped by SIGINT after "), std::string::npos) << hlog;
  EXPECT_FALSE(std::filesystem::exists(dir + "/h.json"));
}

TEST(CliShared, SynthThenMegaDepthRunnerWritesTableAndResumes) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train");
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  const std::string dir = test::TempDir();
  std::string out;
  ASSERT_EQ(test::RunCommand(Cli() + " synth --out " + dir + "/md --textures " + test::Shared("datasets/photos/train") +
                                 " --num-images 4 --size 200x150 --seed 3",
                             &out),
            0)
      << out;
  EXPECT_NE(out.find("pairs"), std::string::npos) << out;
  const std::string eval =
      Cli() + " eval megadepth1500 --data-root " + dir + "/md --pairs " + dir + "/md/pairs_calibrated.txt --detector " +
      test::Reference("detector_L_random.pth") + " --descriptor " + test::Reference("descriptor_B_random.pth") +
      " --size 160x120 -n 400 --threshold 0 --max-pairs 3 --cache-dir " + dir + "/cache -o " + dir + "/r.json";
  ASSERT_EQ(test::RunCommand(eval, &out), 0) << out;
  EXPECT_NE(out.find("| method | AUC@5 | AUC@10 | AUC@20 | pairs |"), std::string::npos) << out;
  EXPECT_NE(out.find("ETA"), std::string::npos) << out;  // progress bar (stderr)
  nlohmann::json j = nlohmann::json::parse(test::ReadBytes(dir + "/r.json"));
  EXPECT_EQ(j["num_pairs"], 3);
  EXPECT_EQ(j["auc"].size(), 3u);
  EXPECT_GT(j["images_computed"].get<int>(), 0);
  EXPECT_GT(j["mean_matches"].get<double>(), 0);
  // Second run: every image comes from the cache, same numbers.
  ASSERT_EQ(test::RunCommand(eval + "2", &out), 0) << out;
  nlohmann::json k = nlohmann::json::parse(test::ReadBytes(dir + "/r.json2"));
  EXPECT_EQ(k["images_computed"], 0);
  EXPECT_EQ(k["auc"], j["auc"]);
  // The LoFTR-style scene info written by synth works as --scene-info too.
  ASSERT_EQ(test::RunCommand(Cli() + " eval megadepth1500 --data-root " + dir + "/md --scene-info " + dir +
                                 "/md/scene_info/synth0003.npz --detector " + test::Reference("detector_L_random.pth") +
                                 " --descriptor " + test::Reference("descriptor_B_random.pth") +
                                 " --size 160x120 -n 400 --max-pairs 1 --no-progress --cache-dir " + dir + "/cache",
                             &out),
            0)
      << out;
  // Missing scene infos: a clear error.
  EXPECT_EQ(test::RunCommand(Cli() + " eval megadepth1500 --data-root " + dir + " --descriptor x.pth", &out), 1);
  EXPECT_NE(out.find("0015_0.1_0.3.npz not found"), std::string::npos) << out;
}

TEST(CliShared, HomographyBenchmarkSiftOnGraf) {
  DEDODE_REQUIRE_SHARED("fixtures/homography");
  std::string out;
  const std::string h = test::Shared("fixtures/homography/");
  ASSERT_EQ(test::RunCommand(Cli() + " eval homography --methods sift --image0 " + h + "graf1.png --image1 " + h +
                                 "graf3.png --homography " + h + "H1to3p.xml",
                             &out),
            0)
      << out;
  EXPECT_NE(out.find("SIFT"), std::string::npos) << out;
  EXPECT_NE(out.find("MMA@3px"), std::string::npos) << out;
  EXPECT_EQ(test::RunCommand(Cli() + " eval homography --methods sift", &out), 1);
  EXPECT_NE(out.find("no pairs"), std::string::npos) << out;
}

// The rotation benchmark end to end: bins, the steered method, SIFT; and
// `match --steerer`.
TEST(CliShared, RotationBenchmarkAndSteeredMatch) {
  DEDODE_REQUIRE_SHARED("datasets/photos/heldout/kodak");
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  std::string out;
  const std::string cmd = Cli() + " eval homography --synthetic-from " + test::Shared("datasets/photos/heldout/kodak") +
                          " --num-pairs 4 --full-rotations --rotation-bins 2 --size 128x128 -n 300 --methods "
                          "dedode,dedode-steered,sift --steerer C4";
  ASSERT_EQ(test::RunCommand(cmd + " -o " + test::TempDir() + "/rot.json", &out), 0) << out;
  EXPECT_NE(out.find("| rotation | pairs |"), std::string::npos) << out;
  EXPECT_NE(out.find("+ C4 max-sim MMA@3 / H@3"), std::string::npos) << out;
  EXPECT_NE(out.find("| 0-180 deg |"), std::string::npos) << out;
  EXPECT_NE(out.find("| 180-360 deg |"), std::string::npos) << out;
  EXPECT_NE(
      test::RunCommand(Cli() + " eval homography --synthetic-from " + test::Shared("datasets/photos/heldout/kodak") +
                           " --num-pairs 1 --methods dedode-steered --size 64x64 --detector " +
                           test::Reference("detector_L_random.pth") + " --descriptor " +
                           test::Reference("descriptor_B_random.pth"),
                       &out),
      0);
  EXPECT_NE(out.find("needs --steerer"), std::string::npos) << out;
  // --descriptor auto (the bundled S, SO2-steerable, when no official file is found: an
  // empty HOME and weights folder) brings its steerer, as in `match`.
  const std::string empty = test::TempDir() + "/no_weights";
  std::filesystem::create_directories(empty);
  ASSERT_EQ(test::RunCommand("HOME=" + empty + " DEDODE_WEIGHTS_DIR=" + empty + " " + Cli() +
                                 " eval homography --synthetic-from " + test::Shared("datasets/photos/heldout/kodak") +
                                 " --num-pairs 1 --methods dedode-steered --size 64x64 -n 100 --descriptor auto",
                             &out),
            0)
      << out;
  EXPECT_NE(out.find("SO2"), std::string::npos) << out;
  const std::string m = Cli() + " match " + test::Reference("im_A.jpg") + " " + test::Reference("im_B.jpg") +
                        " --size 128x128 -n 300 --matcher dual-softmax --steerer C4 --steer-mode max-matches";
  ASSERT_EQ(test::RunCommand(m, &out), 0) << out;
  EXPECT_NE(out.find("steerer: C4 (order 4), max-matches: A rotated by"), std::string::npos) << out;
  EXPECT_NE(test::RunCommand(m + " --steer-mode best", &out), 0);
  EXPECT_NE(out.find("--steer-mode"), std::string::npos) << out;
}

TEST(CliShared, MatchWithDescriptorGFile) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  // A G-architecture checkpoint with the tiny test ViT, combined into one file.
  const std::string dir = test::TempDir();
  models::DecoderConfig cfg = models::DescriptorGConfig();
  cfg.levels[0].refiner.in_dim = 64;
  models::DeDoDeDescriptor g(cfg);
  io::StateDict sd = models::ModuleStateDict(*g);
  for (const auto& [k, t] : io::LoadStateDict(test::Reference("dinov2_tiny_random.pth")).entries)
    sd.entries.emplace_back("dinov2." + k, t);
  io::SaveStateDict(sd, dir + "/tinyG.pth");
  std::string out;
  const std::string cmd = Cli() + " match " + test::Reference("im_A.jpg") + " " + test::Reference("im_B.jpg") +
                          " --detector " + test::Reference("detector_L_random.pth") + " --descriptor " + dir +
                          "/tinyG.pth --dinov2-heads 4 -n 300 --threshold 0 --viz " + dir + "/g.png";
  EXPECT_EQ(test::RunCommand(cmd + " --size 280x224", &out), 0) << out;
  EXPECT_NE(out.find("matches: "), std::string::npos) << out;
  EXPECT_TRUE(std::filesystem::exists(dir + "/g.png"));
  EXPECT_EQ(test::RunCommand(cmd + " --size 288x224", &out), 1);
  EXPECT_NE(out.find("multiples of 14"), std::string::npos) << out;
  EXPECT_NE(test::RunCommand(cmd + " --bogus-flag", &out), 0);
}

// synth writes a COLMAP model and detections; prep-detections rebuilds the same
// detections from the model (text and binary); a tiny training run goes end to end.
TEST(CliShared, SynthPrepDetectionsAndTrain) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train");
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  const std::string dir = test::TempDir();
  std::string out;
  ASSERT_EQ(test::RunCommand(Cli() + " synth --out " + dir + " --textures " + test::Shared("datasets/photos/train") +
                                 " --num-scenes 2 --num-images 4 --size 160x120 --supersample 1 --seed 3",
                             &out),
            0)
      << out;
  const std::string scene = "synth0003";
  const std::string model = dir + "/Undistorted_SfM/" + scene + "/sparse-txt";
  const std::string want = dir + "/prep_scene_info/detections/detections_" + scene + ".npy";
  ASSERT_TRUE(std::filesystem::exists(model + "/points3D.txt"));
  ASSERT_EQ(
      test::RunCommand(Cli() + " prep-detections --model " + model + " --scene-info " + dir + "/prep_scene_info/" +
                           scene + ".npy --output " + dir + "/det.npy --output-3d " + dir + "/det3d.npy",
                       &out),
      0)
      << out;
  const auto a = io::LoadDetectionsNpy(want), b = io::LoadDetectionsNpy(dir + "/det.npy");
  ASSERT_EQ(a.size(), 4u);
  ASSERT_EQ(a.size(), b.size());
  size_t total = 0;
  for (size_t k = 0; k < a.size(); ++k) {
    ASSERT_EQ(a[k].size(), b[k].size());
    for (size_t r = 0; r < a[k].size(); ++r) EXPECT_EQ(a[k][r], b[k][r]);
    total += a[k].size();
  }
  EXPECT_GT(total, 40u);
  // Unknown config keys are refused by name; a tiny run trains and exports.
  std::ofstream(dir + "/bad.json") << R"({"preset": "tiny", "batch_sise": 2})";
  EXPECT_NE(test::RunCommand(Cli() + " train detector --config " + dir + "/bad.json", &out), 0);
  EXPECT_NE(out.find("unknown option 'batch_sise'"), std::string::npos) << out;
  std::ofstream(dir + "/ok.json") << R"({"preset": "tiny", "batch_size": 1, "num_pairs": 3, "eval_pairs": 2,
      "eval_keypoints": 128, "progress": false, "loss": {"num_matches": 64, "inlier_samples": 256},
      "data": {"data_root": ")" << dir
                                  << R"(", "test_scenes": ["synth0004"], "width": 64, "height": 64, "shake": 4}})";
  ASSERT_EQ(test::RunCommand(Cli() + " train detector --config " + dir + "/ok.json --output " + dir + "/run", &out), 0)
      << out;
  EXPECT_NE(out.find("trained steps 0 .. 3 of 3"), std::string::npos) << out;
  EXPECT_TRUE(std::filesystem::exists(dir + "/run/dedode_detector_tiny.pth"));
  EXPECT_TRUE(std::filesystem::exists(dir + "/run/metrics.jsonl"));
  // The descriptor trainer on top of that detector, on homography pairs from photos.
  std::ofstream(dir + "/desc.json") << R"({"preset": "tiny", "batch_size": 1, "num_pairs": 2, "eval_pairs": 1,
      "progress": false, "descriptor": {"detector": ")"
                                    << dir << R"(/run/dedode_detector_tiny.pth", "num_keypoints": 256},
      "homography": {"photos_dir": ")"
                                    << test::Shared("datasets/photos/train/skimage") << R"(", "width": 64, "height": 64,
      "cache_side": 128}})";
  ASSERT_EQ(
      test::RunCommand(Cli() + " train descriptor --config " + dir + "/desc.json --output " + dir + "/drun", &out), 0)
      << out;
  EXPECT_NE(out.find("held-out mutual-NN precision at step 2"), std::string::npos) << out;
  EXPECT_NE(out.find("steps without a ground-truth pair (skipped): "), std::string::npos) << out;
  EXPECT_TRUE(std::filesystem::exists(dir + "/drun/dedode_descriptor_tiny.pth"));
  // The exported descriptor runs in `detect` (architecture read from the file).
  ASSERT_EQ(test::RunCommand(Cli() + " detect " + test::Reference("im_A.jpg") + " --detector " + dir +
                                 "/run/dedode_detector_tiny.pth --descriptor " + dir +
                                 "/drun/dedode_descriptor_tiny.pth --size 128x128 -n 100 -o " + dir + "/k.npy" +
                                 " --descriptions-out " + dir + "/d.npy",
                             &out),
            0)
      << out;
  EXPECT_EQ(io::ReadNpy(dir + "/d.npy").sizes(), at::IntArrayRef({100, 32}));
}

// `train descriptor -h` lists every config key with its default (the B recipe).
TEST(Cli, TrainDescriptorHelpListsEveryOptionWithItsDefault) {
  std::string out;
  ASSERT_EQ(test::RunCommand(Cli() + " train descriptor -h", &out), 0) << out;
  for (const char* want :
       {"\"encoder_lr\": 1e-05", "\"decoder_lr\": 0.0002", "\"batch_size\": 8", "\"inv_temp\": 20.0",
        "\"normalize\": true", "\"num_keypoints\": 5000", "\"photos_dir\"", "\"homography_fraction\"",
        "\"require_valid_warp\": true", "--detector", "--photos", "--print-config"})
    EXPECT_NE(out.find(want), std::string::npos) << want << "\n" << out;
  // --print-config writes a config that reads back to the same options.
  const std::string dir = test::TempDir();
  ASSERT_EQ(test::RunCommand(Cli() + " train descriptor --print-config > " + dir + "/all.json", &out), 0) << out;
  const train::TrainerOptions o = train::ReadTrainerConfig(dir + "/all.json", train::TrainerOptions::Descriptor());
  EXPECT_EQ(train::TrainerConfigJson(o), train::TrainerConfigJson(train::TrainerOptions::Descriptor()));
}

// README's library section is the example project's source, byte for byte (scripts/ci/example.sh
// builds that against the installed package in CI).
TEST(Readme, LibrarySectionIsTheCompiledExample) {
  const std::string root = std::string(DEDODE_SOURCE_DIR) + "/";
  const std::string readme = test::ReadBytes(root + "README.md");
  const std::string begin = "<!-- example: examples/match_two_images/main.cc -->\n```cpp\n";
  const size_t a = readme.find(begin);
  ASSERT_NE(a, std::string::npos) << "README has no example block";
  const size_t b = readme.find("```\n<!-- end example -->", a);
  ASSERT_NE(b, std::string::npos);
  EXPECT_EQ(readme.substr(a + begin.size(), b - a - begin.size()),
            test::ReadBytes(root + "examples/match_two_images/main.cc"));
}

// Typed flags: one parser for --device / --precision, errors name the accepted values.
TEST(CliShared, DeviceAndPrecisionFlagsAreParsedOnce) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  std::string out;
  EXPECT_NE(test::RunCommand(Cli() + " detect " + test::Reference("im_A.jpg") + " --device gpu", &out), 0);
  EXPECT_NE(out.find("cpu or cuda[:N]"), std::string::npos) << out;
  EXPECT_NE(test::RunCommand(Cli() + " detect " + test::Reference("im_A.jpg") + " --precision fp8", &out), 0);
  EXPECT_NE(out.find("fp32, bf16 or fp16"), std::string::npos) << out;
}

// Every public options struct can validate itself (COLMAP style), so entry points call
// Check() instead of repeating the rules.
TEST(Conventions, EveryOptionsStructHasCheck) {
  namespace fs = std::filesystem;
  int structs = 0;
  for (const auto& e : fs::recursive_directory_iterator(std::string(DEDODE_SOURCE_DIR) + "/src/dedode")) {
    if (e.path().extension() != ".h" || e.path().filename() == "test_util.h") continue;
    const std::string text = test::ReadBytes(e.path().string());
    for (size_t p = text.find("\nstruct "); p != std::string::npos; p = text.find("\nstruct ", p + 1)) {
      const size_t name_end = text.find_first_of(" {", p + 8);
      const std::string name = text.substr(p + 8, name_end - p - 8);
      if (name.size() < 7 || name.compare(name.size() - 7, 7, "Options") != 0) continue;
      const size_t end = text.find("\n};", p);
      ++structs;
      EXPECT_NE(text.substr(p, end - p).find("void Check() const;"), std::string::npos)
          << name << " in " << e.path().string() << " has no Check()";
    }
  }
  EXPECT_GE(structs, 30);
}

// Tests that read the shared data (test::Reference or test::Shared: in their body, through
// a helper function of their file, or through their fixture) live in suites named *Shared
// (the CTest label "shared") and start with DEDODE_REQUIRE_SHARED (in the body, or in the
// fixture's SetUp), so that a checkout without ../shared skips them instead of failing.
// A top-level TEST / TEST_F / function runs to the first line that starts with '}'.
TEST(Conventions, TestsReadingSharedDataAreLabelledAndSkip) {
  namespace fs = std::filesystem;
  // Spelled in pieces so that this test's own text does not match.
  const std::vector<std::string> needles = {std::string("test::") + "Reference(", std::string("test::") + "Shared("};
  const std::string require = std::string("DEDODE_REQUIRE_") + "SHARED";
  const auto is_ident = [](char c) { return std::isalnum(static_cast<unsigned char>(c)) != 0 || c == '_'; };
  const auto starts = [](const std::string& t, size_t p, const char* s) {
    return t.compare(p, std::strlen(s), s) == 0;
  };
  const auto trim = [](const std::string& s) {
    const size_t a = s.find_first_not_of(" \t\r\n"), b = s.find_last_not_of(" \t\r\n");
    return a == std::string::npos ? std::string() : s.substr(a, b - a + 1);
  };
  // The definition starting at line start `p`: its first line if that closes it, else up
  // to and including the first '}' at the start of a line.
  const auto definition = [](const std::string& t, size_t p) {
    const size_t eol = t.find('\n', p);
    const std::string first = t.substr(p, eol == std::string::npos ? std::string::npos : eol - p);
    if (!first.empty() && first.back() == '}') return first;
    const size_t end = t.find("\n}", p);
    return t.substr(p, end == std::string::npos ? std::string::npos : end + 2 - p);
  };
  // Whether `t` calls `name(` (not as the tail of a longer identifier).
  const auto calls = [&](const std::string& t, const std::string& name) {
    const std::string call = name + "(";
    for (size_t q = t.find(call); q != std::string::npos; q = t.find(call, q + 1))
      if (q == 0 || !is_ident(t[q - 1])) return true;
    return false;
  };
  struct Block {
    std::string suite, name, text;
    bool fixture;
  };
  const fs::path root = fs::path(DEDODE_SOURCE_DIR) / "src" / "dedode";
  int files = 0, checked = 0;
  std::string offenders;
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    const std::string file = e.path().filename().string();
    if (!e.is_regular_file() || file.size() < 8 || file.compare(file.size() - 8, 8, "_test.cc") != 0) continue;
    ++files;
    const std::string text = test::ReadBytes(e.path().string());
    std::map<std::string, std::string> helpers, fixtures;
    std::vector<Block> tests;
    for (size_t p = 0; p < text.size();) {
      size_t eol = text.find('\n', p);
      if (eol == std::string::npos) eol = text.size();
      const char c = text[p];
      if (starts(text, p, "TEST(") || starts(text, p, "TEST_F(")) {
        const size_t open = text.find('(', p), comma = text.find(',', p), close = text.find(')', p);
        if (comma != std::string::npos && close != std::string::npos && open < comma && comma < close)
          tests.push_back({trim(text.substr(open + 1, comma - open - 1)),
                           trim(text.substr(comma + 1, close - comma - 1)), definition(text, p),
                           starts(text, p, "TEST_F(")});
      } else if (starts(text, p, "class ") || starts(text, p, "struct ")) {
        const size_t q = text.find(' ', p) + 1;
        size_t q_end = q;
        while (q_end < text.size() && is_ident(text[q_end])) ++q_end;
        const size_t end = text.find("\n};", p);
        fixtures[text.substr(q, q_end - q)] =
            text.substr(p, end == std::string::npos ? std::string::npos : end + 3 - p);
      } else if ((std::isalpha(static_cast<unsigned char>(c)) || c == '_') && !starts(text, p, "namespace") &&
                 !starts(text, p, "using") && !starts(text, p, "template")) {
        // A function defined at namespace scope: its name is the identifier before the first '('.
        const size_t paren = text.find('(', p);
        if (paren != std::string::npos && paren < eol) {
          size_t b = paren;
          while (b > p && is_ident(text[b - 1])) --b;
          if (b < paren) helpers[text.substr(b, paren - b)] = definition(text, p);
        }
      }
      p = eol + 1;
    }
    std::set<std::string> shared_helpers;
    const auto reads = [&](const std::string& t) {
      for (const std::string& n : needles)
        if (t.find(n) != std::string::npos) return true;
      for (const std::string& h : shared_helpers)
        if (calls(t, h)) return true;
      return false;
    };
    for (bool changed = true; changed;) {  // helpers calling helpers that read
      changed = false;
      for (const auto& [name, body] : helpers)
        if (!shared_helpers.count(name) && reads(body)) {
          shared_helpers.insert(name);
          changed = true;
        }
    }
    const std::string rel = e.path().lexically_relative(root).string();
    for (const Block& t : tests) {
      const auto f = t.fixture ? fixtures.find(t.suite) : fixtures.end();
      const std::string fixture = f == fixtures.end() ? std::string() : f->second;
      const bool labelled = t.suite.size() >= 6 && t.suite.compare(t.suite.size() - 6, 6, "Shared") == 0;
      if (!labelled && !reads(t.text) && !reads(fixture)) continue;
      ++checked;
      if (!labelled)
        offenders += "  " + rel + ": " + t.suite + "." + t.name + " reads the shared data: name its suite *Shared\n";
      else if (t.text.find(require) == std::string::npos && fixture.find(require) == std::string::npos)
        offenders += "  " + rel + ": " + t.suite + "." + t.name + " does not start with " + require + "\n";
    }
  }
  EXPECT_GE(files, 40);
  EXPECT_GE(checked, 10);  // the scan finds the tests that read ../shared (85 when written)
  EXPECT_EQ(offenders, "") << "tests reading ../shared (util/test_util.h " << require << "):\n" << offenders;
}

}  // namespace
}  // namespace dedode
