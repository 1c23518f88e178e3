// End-to-end tests of `dedode extract / merge / match-pairs / colmap / sfm` on a generated
// scene (dedode synth: exact poses) with the bundled model S and Debian's colmap.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <functional>
#include <thread>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "dedode/feature/lightglue_matcher.h"
#include "dedode/interop/colmap_import.h"
#include "dedode/interop/features_h5.h"
#include "dedode/interop/h5_parts.h"
#include "dedode/interop/matches_h5.h"
#include "dedode/io/checkpoint.h"
#include "dedode/geometry/rotation.h"
#include "dedode/io/colmap_model.h"
#include "dedode/models/state_dict.h"
#include "dedode/test_paths.h"
#include "dedode/util/interrupt.h"
#include "dedode/util/test_signals.h"
#include "dedode/util/test_util.h"

namespace dedode {
namespace {

namespace fs = std::filesystem;

std::string Cli() { return test::CliPath(); }

// Small settings that keep each image at a few tens of ms.
const char* kFast = " --size 320x240 -n 1500";

// One generated scene (10 views, 640x480) for every test here; its images are also copied
// into two subfolders so names contain '/'.
class InteropCliShared : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    DEDODE_REQUIRE_SHARED("datasets/photos/train");
    root_ = test::TempDir();
    std::string out;
    ASSERT_EQ(test::RunCommand(Cli() + " synth --out " + root_ + "/scene --textures " +
                                   test::Shared("datasets/photos/train") + " --num-images 10 --seed 3",
                               &out),
              0)
        << out;
    for (const auto& e : fs::directory_iterator(root_ + "/scene/Undistorted_SfM")) scene_ = e.path().string();
    images_ = scene_ + "/images";
    nested_ = root_ + "/nested";
    int k = 0;
    for (const auto& e : fs::directory_iterator(images_)) {
      const fs::path sub = fs::path(nested_) / (k++ % 2 ? "left" : "right/deeper");
      fs::create_directories(sub);
      fs::copy_file(e.path(), sub / e.path().filename());
    }
  }
  // googletest 1.12 runs the tests even when SetUpTestSuite skipped: skip each one too.
  void SetUp() override { DEDODE_REQUIRE_SHARED("datasets/photos/train"); }
  static std::string root_, scene_, images_, nested_;
};
std::string InteropCliShared::root_, InteropCliShared::scene_, InteropCliShared::images_, InteropCliShared::nested_;

double AngleDeg(const cv::Matx33d& R) {
  const double c = std::clamp((cv::trace(R) - 1) / 2, -1.0, 1.0);
  return std::acos(c) * 180 / M_PI;
}

// Groups an interrupted run left committed for `output` (its parts and the file itself),
// as the next run will count them.
int CommittedGroups(const std::string& output) {
  interop::PartedH5Writer probe(output);
  return static_cast<int>(probe.done_count());
}

TEST_F(InteropCliShared, ExtractResumesAfterKill9) {
  const std::string dir = test::TempDir(), out = dir + "/features.h5";
  const std::string cmd = Cli() + " extract " + nested_ + " -o " + out + kFast + " --commit-every 1";
  const pid_t pid = test::SpawnShell(cmd, dir + "/first.log");
  ASSERT_GE(pid, 0);
  // Kill -9 as soon as two parts are committed (mid-run: 10 images, one part each).
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  int parts = 0;
  while (std::chrono::steady_clock::now() < deadline) {
    parts = 0;
    if (fs::is_directory(out + ".parts"))
      for (const auto& e : fs::directory_iterator(out + ".parts")) parts += e.path().extension() == ".h5";
    if (parts >= 2) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_GE(parts, 2) << test::ReadBytes(dir + "/first.log");
  ASSERT_TRUE(WIFSIGNALED(status)) << "finished before the kill: " << test::ReadBytes(dir + "/first.log");
  EXPECT_FALSE(fs::exists(out));               // never half-written: it appears only at the end
  const int committed = CommittedGroups(out);  // what the killed run committed is readable
  EXPECT_GE(committed, 2);
  EXPECT_LT(committed, 10);
  std::string log;
  ASSERT_EQ(test::RunCommand(cmd, &log), 0) << log;
  EXPECT_NE(
      log.find(std::to_string(10 - committed) + " images extracted, " + std::to_string(committed) + " already there"),
      std::string::npos)
      << log;
  EXPECT_FALSE(fs::exists(out + ".parts"));
  const io::H5File f(out, io::H5File::Mode::kRead);
  const auto names = interop::ListFeatureNames(f);
  ASSERT_EQ(names.size(), 10u);
  EXPECT_EQ(names[0].rfind("left/", 0), 0u);
  EXPECT_NE(names.back().find("right/deeper/"), std::string::npos);
  // A run with nothing left to do changes nothing.
  ASSERT_EQ(test::RunCommand(cmd, &log), 0) << log;
  EXPECT_NE(log.find("0 images extracted, 10 already there"), std::string::npos) << log;
}

// SIGTERM mid-extract: the image in flight is finished, the open part (nothing was
// committed yet with --commit-every 100) is committed, exit 143; the rerun extracts
// exactly the rest. SIGINT mid-match-pairs the same, exit 130.
TEST_F(InteropCliShared, SignalsStopCleanlyAndTheRerunResumes) {
  const std::string dir = test::TempDir(), out = dir + "/features.h5";
  const std::string cmd = Cli() + " extract " + images_ + " -o " + out + " -n 1500 --commit-every 100 --prefetch 1";
  int status = test::SignalAfter(cmd, dir + "/first.log", SIGTERM, "engine:", std::chrono::milliseconds(900));
  const std::string first = test::ReadBytes(dir + "/first.log");
  ASSERT_TRUE(WIFEXITED(status)) << first;
  ASSERT_EQ(WEXITSTATUS(status), 143) << first;
  EXPECT_NE(first.find("stopped by SIGTERM"), std::string::npos) << first;
  EXPECT_NE(first.find("run the same command again to resume"), std::string::npos) << first;
  EXPECT_EQ(test::CountTemporaryFiles(out + ".parts"), 0);
  EXPECT_FALSE(fs::exists(out));
  const int committed = CommittedGroups(out);
  ASSERT_GE(committed, 1);
  ASSERT_LT(committed, 10) << first;
  EXPECT_NE(first.find(std::to_string(committed) + " images extracted, 0 already there"), std::string::npos) << first;
  std::string log;
  ASSERT_EQ(test::RunCommand(cmd, &log), 0) << log;
  EXPECT_NE(
      log.find(std::to_string(10 - committed) + " images extracted, " + std::to_string(committed) + " already there"),
      std::string::npos)
      << log;

  const std::string m = dir + "/matches.h5";
  const std::string mp = Cli() + " match-pairs --features " + out + " --pairs exhaustive -o " + m +
                         " --matcher lightglue --lightglue S --commit-every 1000";
  status = test::SignalAfter(mp, dir + "/match.log", SIGINT, "match-pairs: LightGlue", std::chrono::milliseconds(1500));
  const std::string mlog = test::ReadBytes(dir + "/match.log");
  ASSERT_TRUE(WIFEXITED(status)) << mlog;
  ASSERT_EQ(WEXITSTATUS(status), 130) << mlog;
  EXPECT_NE(mlog.find("stopped by SIGINT"), std::string::npos) << mlog;
  EXPECT_EQ(test::CountTemporaryFiles(m + ".parts"), 0);
  const int pairs_done = CommittedGroups(m);
  ASSERT_GE(pairs_done, 1);
  ASSERT_LT(pairs_done, 45) << mlog;
  ASSERT_EQ(test::RunCommand(mp, &log), 0) << log;
  EXPECT_NE(
      log.find(std::to_string(45 - pairs_done) + " pairs matched, " + std::to_string(pairs_done) + " already there"),
      std::string::npos)
      << log;
}

TEST_F(InteropCliShared, ShardsMergeToTheWholeFolder) {
  const std::string dir = test::TempDir();
  std::string log;
  for (int k = 1; k <= 2; ++k)
    ASSERT_EQ(test::RunCommand(Cli() + " extract " + nested_ + " -o " + dir + "/f" + std::to_string(k) +
                                   ".h5 --shard " + std::to_string(k) + "/2" + kFast,
                               &log),
              0)
        << log;
  ASSERT_EQ(test::RunCommand(Cli() + " merge " + dir + "/f1.h5 " + dir + "/f2.h5 -o " + dir + "/f.h5", &log), 0) << log;
  EXPECT_NE(log.find("10 groups from 2 files"), std::string::npos) << log;
  // -o the first input (spelled another way): f2's groups are added to a copy of f1, with
  // the same groups; the copy keeps f1's mode (a rebuild would get the umask's 0644).
  namespace fs = std::filesystem;
  fs::copy_file(dir + "/f1.h5", dir + "/e.h5");
  fs::permissions(dir + "/e.h5", fs::perms::owner_read | fs::perms::owner_write | fs::perms::group_read,
                  fs::perm_options::replace);
  ASSERT_EQ(test::RunCommand(Cli() + " merge " + dir + "/e.h5 " + dir + "/f2.h5 -o " + dir + "/./e.h5", &log), 0)
      << log;
  EXPECT_NE(log.find("10 groups from 2 files"), std::string::npos) << log;
  EXPECT_EQ(fs::status(dir + "/e.h5").permissions(),
            fs::perms::owner_read | fs::perms::owner_write | fs::perms::group_read);
  EXPECT_EQ(interop::ListFeatureNames(io::H5File(dir + "/e.h5", io::H5File::Mode::kRead)),
            interop::ListFeatureNames(io::H5File(dir + "/f.h5", io::H5File::Mode::kRead)));
  const std::string extended = test::ReadBytes(dir + "/e.h5");
  EXPECT_NE(test::RunCommand(Cli() + " merge " + dir + "/e.h5 " + dir + "/f2.h5 -o " + dir + "/e.h5", &log), 0);
  EXPECT_NE(log.find("is in both"), std::string::npos) << log;
  EXPECT_EQ(test::ReadBytes(dir + "/e.h5"), extended);
  EXPECT_EQ(test::CountTemporaryFiles(dir), 0);
  EXPECT_NE(test::RunCommand(Cli() + " merge " + dir + "/f1.h5 " + dir + "/f1.h5 -o " + dir + "/g.h5", &log), 0);
  EXPECT_NE(log.find("is in both"), std::string::npos) << log;
  EXPECT_NE(test::RunCommand(Cli() + " extract " + nested_ + " -o " + dir + "/x.h5 --shard 3/2", &log), 0);
  EXPECT_NE(log.find("--shard"), std::string::npos) << log;
}

// --shard auto as array jobs run it: extract shards from Slurm array tasks, match-pairs
// shards from Kubernetes Indexed Job indices, each its own file, then `dedode merge`; the
// merged datasets equal one process's, value for value (float32: byte for byte).
TEST_F(InteropCliShared, ShardAutoFromArrayJobsEqualsOneProcess) {
  const std::string dir = test::TempDir();
  std::string log;
  const std::string clean = "env -u SLURM_ARRAY_TASK_ID -u JOB_COMPLETION_INDEX ";
  ASSERT_EQ(test::RunCommand(Cli() + " extract " + nested_ + " -o " + dir + "/all.h5" + kFast, &log), 0) << log;
  for (int t = 0; t < 2; ++t)
    ASSERT_EQ(test::RunCommand("SLURM_ARRAY_TASK_ID=" + std::to_string(t + 4) +
                                   " SLURM_ARRAY_TASK_MIN=4 SLURM_ARRAY_TASK_MAX=5 SLURM_ARRAY_TASK_COUNT=2 " + Cli() +
                                   " extract " + nested_ + " -o " + dir + "/f" + std::to_string(t) +
                                   ".h5 --shard auto" + kFast,
                               &log),
              0)
        << log;
  EXPECT_NE(log.find("shard 2/2 from the slurm-array environment"), std::string::npos) << log;
  ASSERT_EQ(test::RunCommand(Cli() + " merge " + dir + "/f0.h5 " + dir + "/f1.h5 -o " + dir + "/f.h5", &log), 0) << log;
  const io::H5File all(dir + "/all.h5", io::H5File::Mode::kRead), merged(dir + "/f.h5", io::H5File::Mode::kRead);
  const std::vector<std::string> names = interop::ListFeatureNames(all);
  ASSERT_EQ(names.size(), 10u);
  ASSERT_EQ(interop::ListFeatureNames(merged).size(), names.size());
  for (const std::string& n : names) {
    const feature::ImageFeatures a = interop::ReadFeatures(all, n), b = interop::ReadFeatures(merged, n);
    EXPECT_TRUE(at::equal(a.keypoints, b.keypoints)) << n;
    EXPECT_TRUE(at::equal(a.descriptions, b.descriptions)) << n;
    EXPECT_TRUE(at::equal(a.scores, b.scores)) << n;
  }
  const std::string mp = Cli() + " match-pairs --features " + dir + "/all.h5 --pairs exhaustive --matcher dual-softmax";
  ASSERT_EQ(test::RunCommand(clean + mp + " -o " + dir + "/m_all.h5", &log), 0) << log;
  std::string parts;
  for (int t = 0; t < 3; ++t) {
    ASSERT_EQ(test::RunCommand("JOB_COMPLETION_INDEX=" + std::to_string(t) + " DEDODE_SHARD_COUNT=3 " + mp + " -o " +
                                   dir + "/m" + std::to_string(t) + ".h5 --shard auto",
                               &log),
              0)
        << log;
    EXPECT_NE(log.find("shard " + std::to_string(t + 1) + "/3: 15 of 45 pairs"), std::string::npos) << log;
    parts += " " + dir + "/m" + std::to_string(t) + ".h5";
  }
  ASSERT_EQ(test::RunCommand(Cli() + " merge" + parts + " -o " + dir + "/m.h5", &log), 0) << log;
  const io::H5File m_all(dir + "/m_all.h5", io::H5File::Mode::kRead), m(dir + "/m.h5", io::H5File::Mode::kRead);
  int pairs = 0;
  for (size_t i = 0; i < names.size(); ++i)
    for (size_t j = i + 1; j < names.size(); ++j) {
      const interop::PairMatchesRead a = interop::ReadPairMatches(m_all, names[i], names[j]);
      const interop::PairMatchesRead b = interop::ReadPairMatches(m, names[i], names[j]);
      ASSERT_TRUE(a.found && b.found) << names[i] << " " << names[j];
      EXPECT_TRUE(at::equal(a.indices, b.indices));
      EXPECT_TRUE(at::equal(a.scores, b.scores));
      ++pairs;
    }
  EXPECT_EQ(pairs, 45);
  // No array job in the environment, or half of one: one clear error each.
  EXPECT_NE(test::RunCommand(clean + mp + " -o " + dir + "/x.h5 --shard auto", &log), 0);
  EXPECT_NE(log.find("no array job"), std::string::npos) << log;
  EXPECT_NE(test::RunCommand("JOB_COMPLETION_INDEX=1 " + mp + " -o " + dir + "/x.h5 --shard auto", &log), 0);
  EXPECT_NE(log.find("DEDODE_SHARD_COUNT"), std::string::npos) << log;
}

TEST_F(InteropCliShared, SfmRegistersTheSceneWithTrueRotations) {
  const std::string out = test::TempDir() + "/sfm";
  std::string log;
  // The generated cameras (fx != fy by up to 1%, principal points up to 4 px off centre) are
  // given as known, as a calibrated rig would be: estimating them (COLMAP's one-focal
  // SIMPLE_RADIAL) costs up to 1.7 degrees here (docs/BENCHMARKS.md).
  ASSERT_EQ(test::RunCommand(Cli() + " sfm " + images_ + " --out " + out + " --size 512x384 -n 4000 --cameras " +
                                 scene_ + "/sparse-txt",
                             &log),
            0)
      << log;
  EXPECT_NE(log.find("match-pairs ["), std::string::npos) << log;  // progress lines
  EXPECT_NE(log.find("sfm: registered"), std::string::npos) << log;
  const io::ColmapModel est = io::ReadColmapModel(out + "/sparse/0");
  const io::ColmapModel txt = io::ReadColmapModel(out + "/sparse/0-txt");
  EXPECT_EQ(txt.images.size(), est.images.size());
  const io::ColmapModel gt = io::ReadColmapModel(scene_ + "/sparse-txt");
  std::map<std::string, cv::Matx33d> truth, found;
  for (const auto& [id, im] : gt.images) truth[im.name] = geometry::QvecToRotation(im.qvec);
  for (const auto& [id, im] : est.images) found[im.name] = geometry::QvecToRotation(im.qvec);
  EXPECT_GE(found.size(), 9u) << log;  // >= 90% of the 10 images
  double worst = 0;
  int pairs = 0;
  for (const auto& [a, Ra] : found)
    for (const auto& [b, Rb] : found) {
      if (a >= b) continue;
      ASSERT_TRUE(truth.count(a) && truth.count(b)) << a << " " << b;
      const cv::Matx33d rel_est = Rb * Ra.t(), rel_gt = truth[b] * truth[a].t();
      worst = std::max(worst, AngleDeg(rel_est * rel_gt.t()));
      ++pairs;
    }
  EXPECT_LT(worst, 1.0) << pairs << " pairs";
  RecordProperty("worst_relative_rotation_error_deg", std::to_string(worst));
  std::cout << "sfm: " << found.size() << " registered, worst relative rotation error " << worst << " deg over "
            << pairs << " pairs\n";

  // The pieces on their own: match-pairs resumes (nothing to redo), colmap refuses to
  // overwrite without --overwrite and rewrites the same database with it.
  ASSERT_EQ(test::RunCommand(Cli() + " match-pairs --features " + out + "/features.h5 --pairs " + out +
                                 "/pairs.txt -o " + out + "/matches.h5",
                             &log),
            0)
      << log;
  EXPECT_NE(log.find("0 pairs matched, 45 already there"), std::string::npos) << log;
  const std::string colmap = Cli() + " colmap --features " + out + "/features.h5 --matches " + out +
                             "/matches.h5 --database " + out + "/database.db";
  EXPECT_NE(test::RunCommand(colmap, &log), 0);
  EXPECT_NE(log.find("--overwrite"), std::string::npos) << log;
  ASSERT_EQ(test::RunCommand(colmap + " --overwrite", &log), 0) << log;
  EXPECT_NE(log.find("10 images, 10 cameras (0 focal lengths from EXIF), 45 pairs"), std::string::npos) << log;
  EXPECT_NE(test::RunCommand(colmap + " --overwrite --cameras " + root_, &log), 0);  // not a model
  EXPECT_NE(log.find(root_), std::string::npos) << log;
}

// A stop during COLMAP's steps of `sfm` reaches the tool (a `kill` of dedode alone would
// not): here a stand-in colmap that waits 60 s and notes the SIGTERM it gets; sfm exits 143
// at once, keeps features.h5 / matches.h5 / database.db and says how to resume. The COLMAP
// import itself, stopped, writes nothing and leaves an existing database as it was.
TEST_F(InteropCliShared, SfmPassesAStopToColmapAndAStoppedImportWritesNothing) {
  const std::string dir = test::TempDir(), out = dir + "/sfm", fake = dir + "/colmap.sh";
  test::WriteBytes(fake, "#!/bin/sh\ntrap 'kill $pid; echo \"$1 got SIGTERM\" >> " + dir +
                             "/fake.log; exit 143' TERM\nsleep 60 &\npid=$!\necho \"$1 started\" >> " + dir +
                             "/fake.log\nwait\n");
  fs::permissions(fake, fs::perms::owner_all);
  const std::string cmd =
      Cli() + " sfm " + images_ + " --out " + out + kFast + " --matcher dual-softmax --colmap " + fake;
  const auto t0 = std::chrono::steady_clock::now();
  const int status = test::SignalWhen(cmd, dir + "/sfm.log", SIGTERM, [&](const std::string&) {
    return fs::exists(dir + "/fake.log") && test::ReadBytes(dir + "/fake.log").find("started") != std::string::npos;
  });
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const std::string log = test::ReadBytes(dir + "/sfm.log");
  ASSERT_TRUE(WIFEXITED(status)) << log;
  EXPECT_EQ(WEXITSTATUS(status), 143) << log;
  EXPECT_LT(seconds, 50) << log;  // not the stand-in's 60 s
  EXPECT_NE(log.find("stopped by SIGTERM during colmap matches_importer"), std::string::npos) << log;
  EXPECT_NE(log.find("run the same command again to resume"), std::string::npos) << log;
  EXPECT_NE(test::ReadBytes(dir + "/fake.log").find("matches_importer got SIGTERM"), std::string::npos);
  const std::string db = out + "/database.db";
  ASSERT_TRUE(fs::exists(db));
  ASSERT_TRUE(fs::exists(out + "/matches.h5"));

  test::WriteBytes(db, "not a database: must stay as it is");  // differs from any import's output
  const std::string before = test::ReadBytes(db);
  interop::ColmapImportOptions o;
  o.overwrite = true;
  interop::ColmapImportReport r;
  {
    struct Reset {
      ~Reset() { util::RequestStopForTest(0); }
    } reset;
    util::RequestStopForTest(SIGTERM);
    r = interop::ImportToColmap("", out + "/features.h5", out + "/matches.h5", {}, db, o);
  }
  EXPECT_TRUE(r.stopped);
  EXPECT_EQ(test::ReadBytes(db), before);
  EXPECT_EQ(test::CountTemporaryFiles(out), 0);
  EXPECT_FALSE(interop::ImportToColmap("", out + "/features.h5", out + "/matches.h5", {}, db, o).stopped);
}

TEST_F(InteropCliShared, ImageListAndMissingPairImages) {
  const std::string dir = test::TempDir();
  std::string log;
  fs::path first;
  for (const auto& e : fs::recursive_directory_iterator(nested_))
    if (e.is_regular_file()) first = fs::relative(e.path(), nested_);
  test::WriteBytes(dir + "/list.txt", "# one image\n" + first.string() + "\n");
  ASSERT_EQ(test::RunCommand(
                Cli() + " extract " + nested_ + " -o " + dir + "/f.h5 --image-list " + dir + "/list.txt" + kFast, &log),
            0)
      << log;
  EXPECT_EQ(interop::ListFeatureNames(io::H5File(dir + "/f.h5", io::H5File::Mode::kRead)),
            std::vector<std::string>{first.string()});
  test::WriteBytes(dir + "/empty.txt", "# nothing\n");
  EXPECT_NE(
      test::RunCommand(Cli() + " extract " + nested_ + " -o " + dir + "/g.h5 --image-list " + dir + "/empty.txt", &log),
      0);
  EXPECT_NE(log.find("no image names"), std::string::npos) << log;
  test::WriteBytes(dir + "/pairs.txt", first.string() + " left/nope.jpg\n");
  EXPECT_NE(
      test::RunCommand(
          Cli() + " match-pairs --features " + dir + "/f.h5 --pairs " + dir + "/pairs.txt -o " + dir + "/m.h5", &log),
      0);
  EXPECT_NE(log.find("no features for 'left/nope.jpg'"), std::string::npos) << log;
  EXPECT_FALSE(fs::exists(dir + "/m.h5"));
}

// match-pairs --matcher lightglue: the matches the library's LightGlueMatcher gives on the
// features read back from features.h5 (keypoints back in dedode's convention, sizes from
// image_size); without --lightglue it says what to name.
TEST_F(InteropCliShared, MatchPairsWithLightGlue) {
  const std::string dir = test::TempDir();
  models::LightGlueConfig c;
  c.input_dim = 128;
  c.descriptor_dim = 32;
  c.n_layers = 2;
  c.num_heads = 2;
  at::manual_seed(9);
  const models::LightGlue net(c);
  io::SaveStateDict(models::ModuleStateDict(*net), dir + "/lg.pth");
  std::string log;
  ASSERT_EQ(test::RunCommand(Cli() + " extract " + images_ + " -o " + dir + "/f.h5" + kFast, &log), 0) << log;
  const std::string mp = Cli() + " match-pairs --features " + dir + "/f.h5 --pairs sequential --window 2 -o " + dir +
                         "/m.h5 --matcher lightglue --threshold 0";
  EXPECT_NE(test::RunCommand(mp, &log), 0);
  EXPECT_NE(log.find("name them: --lightglue dedodeb"), std::string::npos) << log;
  ASSERT_EQ(test::RunCommand(mp + " --lightglue " + dir + "/lg.pth", &log), 0) << log;
  EXPECT_NE(log.find("LightGlue 2 layers, d 32"), std::string::npos) << log;
  const io::H5File features(dir + "/f.h5", io::H5File::Mode::kRead);
  const io::H5File matches(dir + "/m.h5", io::H5File::Mode::kRead);
  const std::vector<std::string> names = interop::ListFeatureNames(features);
  ASSERT_GE(names.size(), 2u);
  const feature::ImageFeatures a = interop::ReadFeatures(features, names[0]);
  const feature::ImageFeatures b = interop::ReadFeatures(features, names[1]);
  feature::LightGlueOptions o;
  o.filter_threshold = 0;
  const feature::LightGlueMatcher m(net, o);
  const feature::LightGlueResult r =
      m.Match({a.keypoints, a.descriptions, a.width, a.height}, {b.keypoints, b.descriptions, b.width, b.height});
  const interop::PairMatchesRead got = interop::ReadPairMatches(matches, names[0], names[1]);
  ASSERT_TRUE(got.found);
  EXPECT_TRUE(at::equal(got.indices, r.matches.indices));
  EXPECT_LT(test::MaxAbsDiff(got.scores, r.matches.probabilities), 1e-6);
  EXPECT_GT(r.matches.indices.size(0), 0);
}

// sfm checks that the matcher and the steerer take the descriptor's descriptions once the
// networks are loaded, before extracting any image: a LightGlue trained for other
// descriptions, or a steerer file of another size, fails at once, not after hours of
// extraction.
TEST(InteropCli, SfmRefusesAMatcherOrSteererOfAnotherDimensionBeforeExtracting) {
  const std::string dir = test::TempDir();
  fs::create_directories(dir + "/imgs");
  cv::Mat a = cv::imread(std::string(DEDODE_SOURCE_DIR) + "/examples/data/im_A.jpg");
  ASSERT_FALSE(a.empty());
  cv::resize(a, a, cv::Size(160, 120), 0, 0, cv::INTER_AREA);
  for (const char* name : {"a.jpg", "b.jpg"}) cv::imwrite(dir + "/imgs/" + name, a);
  models::LightGlueConfig c;
  c.input_dim = 64;  // the bundled S gives 128
  c.descriptor_dim = 32;
  c.n_layers = 1;
  c.num_heads = 2;
  io::SaveStateDict(models::ModuleStateDict(*models::LightGlue(c)), dir + "/lg64.pth");
  const std::string sfm = test::CliPath() + " sfm " + dir + "/imgs --size 160x120 -n 200 --out " + dir + "/out";
  std::string log;
  EXPECT_NE(test::RunCommand(sfm + " --matcher lightglue --lightglue " + dir + "/lg64.pth", &log), 0);
  EXPECT_NE(log.find("gives 128-dimensional descriptions, but the LightGlue weights take 64"), std::string::npos)
      << log;
  EXPECT_EQ(log.find("kp)"), std::string::npos) << "an image was extracted first:\n" << log;
  EXPECT_EQ(log.find("[2/5]"), std::string::npos) << log;
  DEDODE_REQUIRE_PYTHON("torch");
  ASSERT_EQ(test::RunCommand("/usr/bin/python3 -c \"import torch; torch.save(torch.eye(64), '" + dir + "/st64.pth')\""),
            0);
  EXPECT_NE(test::RunCommand(sfm + " --matcher dual-softmax --steerer " + dir + "/st64.pth", &log), 0);
  EXPECT_NE(log.find("gives 128-dimensional descriptions, but the steerer does not fit them"), std::string::npos)
      << log;
  EXPECT_EQ(log.find("kp)"), std::string::npos) << "an image was extracted first:\n" << log;
}

// sfm refuses, before any extraction, a folder whose names COLMAP's pairs list cannot hold
// (blanks: they used to fail only when pairs.txt was written, after the extraction) and a
// folder of fewer than 2 images; `colmap --pairs` of an empty list is not "every pair".
TEST(InteropCli, SfmRefusesBlankNamesAndSingleImagesAndColmapAnEmptyPairsList) {
  const std::string dir = test::TempDir();
  cv::Mat a = cv::imread(std::string(DEDODE_SOURCE_DIR) + "/examples/data/im_A.jpg");
  ASSERT_FALSE(a.empty());
  cv::resize(a, a, cv::Size(160, 120), 0, 0, cv::INTER_AREA);
  fs::create_directories(dir + "/blank");
  fs::create_directories(dir + "/one");
  for (const char* name : {"blank/my photo.jpg", "blank/b.jpg", "one/a.jpg"}) cv::imwrite(dir + "/" + name, a);
  std::string log;
  const std::string sfm = test::CliPath() + " sfm --size 160x120 -n 200 --matcher dual-softmax ";
  EXPECT_NE(test::RunCommand(sfm + dir + "/blank --out " + dir + "/o1", &log), 0);
  EXPECT_NE(log.find("image name 'my photo.jpg' contains a blank"), std::string::npos) << log;
  EXPECT_EQ(log.find("[1/5]"), std::string::npos) << "extracted first:\n" << log;
  EXPECT_NE(test::RunCommand(sfm + dir + "/one --out " + dir + "/o2", &log), 0);
  EXPECT_NE(log.find("sfm: needs at least 2 images, found 1"), std::string::npos) << log;
  // Pairs the pairs step would refuse, refused before the extraction too: two names with one
  // hloc key (exhaustive pairs give both a common partner), a sequential pair of two '#' names.
  fs::create_directories(dir + "/keys/a");
  fs::create_directories(dir + "/hash");
  for (const char* name : {"keys/a/b.jpg", "keys/a-b.jpg", "keys/c.jpg", "hash/#1.jpg", "hash/#2.jpg", "hash/c.jpg"})
    cv::imwrite(dir + "/" + name, a);
  EXPECT_NE(test::RunCommand(sfm + dir + "/keys --out " + dir + "/o3", &log), 0);
  EXPECT_NE(log.find("have the same hloc pair key"), std::string::npos) << log;
  EXPECT_EQ(log.find("[1/5]"), std::string::npos) << "extracted first:\n" << log;
  EXPECT_NE(test::RunCommand(sfm + dir + "/hash --out " + dir + "/o4 --pairs sequential --window 1", &log), 0);
  EXPECT_NE(log.find("start with '#'"), std::string::npos) << log;
  EXPECT_EQ(log.find("[1/5]"), std::string::npos) << "extracted first:\n" << log;
  test::WriteBytes(dir + "/empty.txt", "# no pairs\n");
  EXPECT_NE(test::RunCommand(test::CliPath() + " colmap --features " + dir + "/f.h5 --matches " + dir +
                                 "/m.h5 --database " + dir + "/d.db --pairs " + dir + "/empty.txt",
                             &log),
            0);
  EXPECT_NE(log.find("empty.txt lists no pairs"), std::string::npos) << log;
}

// match-pairs --steerer on a collection of turned copies (0, 90 and 180 degrees) of one
// photo: with the bundled S's steerer (SO2) most matches of every pair land on the true
// rotation, for dual-softmax and for LightGlue-S; unsteered, almost none do. `auto` takes
// the steerer extract recorded in features.h5; the flag's errors.
TEST(InteropCli, MatchPairsSteersTurnedImages) {
  const std::string dir = test::TempDir();
  fs::create_directories(dir + "/imgs");
  cv::Mat a = cv::imread(std::string(DEDODE_SOURCE_DIR) + "/examples/data/im_A.jpg"), b, c;
  ASSERT_FALSE(a.empty());
  cv::resize(a, a, cv::Size(480, 360), 0, 0, cv::INTER_AREA);
  cv::rotate(a, b, cv::ROTATE_90_COUNTERCLOCKWISE);
  cv::rotate(a, c, cv::ROTATE_180);
  ASSERT_TRUE(cv::imwrite(dir + "/imgs/a.png", a) && cv::imwrite(dir + "/imgs/b.png", b) &&
              cv::imwrite(dir + "/imgs/c.png", c));
  std::string log;
  // The bundled S named: `auto` would take official L / B where their files are installed.
  ASSERT_EQ(test::RunCommand(Cli() + " extract " + dir + "/imgs -o " + dir +
                                 "/f.h5 --detector S --descriptor S --size 320x320 -n 1500",
                             &log),
            0)
      << log;
  const io::H5File features(dir + "/f.h5", io::H5File::Mode::kRead);
  // Where a pixel of a (480 x 360) lands in each image, edges at 0 and W (dedode's convention).
  const auto truth = [](const std::string& name, const at::Tensor& p) {
    const at::Tensor x = p.select(1, 0), y = p.select(1, 1);
    if (name == "b.png") return at::stack({y, 480 - x}, 1);  // 90 degrees counter-clockwise
    if (name == "c.png") return at::stack({480 - x, 360 - y}, 1);
    return p.clone();
  };
  // Per pair: matches, and those within 4 px (1.5 original px per inference px) of the truth.
  const auto score = [&](const std::string& matches_path) {
    const io::H5File mf(matches_path, io::H5File::Mode::kRead);
    std::vector<std::pair<int64_t, int64_t>> out;
    for (const auto& [n0, n1] :
         std::vector<std::pair<std::string, std::string>>{{"a.png", "b.png"}, {"a.png", "c.png"}, {"b.png", "c.png"}}) {
      const interop::PairMatchesRead m = interop::ReadPairMatches(mf, n0, n1);
      EXPECT_TRUE(m.found) << n0 << " " << n1;
      if (!m.found) continue;
      const feature::ImageFeatures f0 = interop::ReadFeatures(features, n0), f1 = interop::ReadFeatures(features, n1);
      const at::Tensor p0 = f0.keypoints.index_select(0, m.indices.select(1, 0));
      const at::Tensor p1 = f1.keypoints.index_select(0, m.indices.select(1, 1));
      // b -> a undoes the quarter turn: (u, v) -> (480 - v, u).
      const at::Tensor q0 = n0 == "b.png" ? at::stack({480 - p0.select(1, 1), p0.select(1, 0)}, 1) : p0;
      const at::Tensor d = (truth(n1, q0) - p1).norm(2, 1);
      out.emplace_back(m.indices.size(0), d.lt(4).sum().item<int64_t>());
    }
    return out;
  };
  const std::string mp = Cli() + " match-pairs --features " + dir + "/f.h5 --pairs exhaustive";
  for (const std::string matcher : {"dual-softmax", "lightglue --lightglue dedode_lightglue_S.pth"}) {
    SCOPED_TRACE(matcher);
    const std::string tag = matcher.substr(0, 4);
    ASSERT_EQ(test::RunCommand(mp + " --matcher " + matcher + " --steerer SO2 -o " + dir + "/s" + tag + ".h5", &log), 0)
        << log;
    EXPECT_NE(log.find("; steerer SO2, "), std::string::npos) << log;
    ASSERT_EQ(test::RunCommand(mp + " --matcher " + matcher + " -o " + dir + "/u" + tag + ".h5", &log), 0) << log;
    for (const auto& [n, right] : score(dir + "/s" + tag + ".h5")) {
      std::cout << "[steered match-pairs] " << matcher << ": " << right << " of " << n << " right\n";
      EXPECT_GE(right, 400);
      EXPECT_GE(right, 0.85 * n);
    }
    for (const auto& [n, right] : score(dir + "/u" + tag + ".h5")) EXPECT_LE(right, 0.1 * n + 5);
  }
  // extract recorded S's steerer: auto takes it, the default (none) names it.
  EXPECT_NE(log.find("the descriptor of " + dir + "/f.h5 is steerable (SO2:8)"), std::string::npos) << log;
  ASSERT_EQ(test::RunCommand(mp + " --steerer auto -o " + dir + "/auto.h5", &log), 0) << log;
  EXPECT_NE(log.find("; steerer SO2:8, "), std::string::npos) << log;
  for (const auto& [n, right] : score(dir + "/auto.h5")) EXPECT_GE(right, 0.85 * n);
  // An upright descriptor records none; a file without the record (hloc's) makes auto an error.
  ASSERT_EQ(test::RunCommand(Cli() + " extract " + dir + "/imgs -o " + dir +
                                 "/fu.h5 --detector S --descriptor S-upright --size 160x160 -n 200",
                             &log),
            0)
      << log;
  const std::string mpu = Cli() + " match-pairs --features " + dir + "/fu.h5 --pairs exhaustive";
  ASSERT_EQ(test::RunCommand(mpu + " --steerer auto -o " + dir + "/u_auto.h5", &log), 0) << log;
  EXPECT_EQ(log.find("; steerer"), std::string::npos) << log;
  ASSERT_EQ(test::RunCommand(mpu + " --steerer SO2 -o " + dir + "/u_so2.h5", &log), 0) << log;
  EXPECT_NE(log.find("records an upright descriptor"), std::string::npos) << log;
  {
    io::H5File plain(dir + "/plain.h5", io::H5File::Mode::kCreate);
    for (const char* n : {"a.png", "b.png"})
      interop::WriteFeatures(plain, n, interop::ReadFeatures(features, n), 320, 320);
  }
  EXPECT_NE(test::RunCommand(Cli() + " match-pairs --features " + dir + "/plain.h5 --pairs exhaustive -o " + dir +
                                 "/x.h5 --steerer auto",
                             &log),
            0);
  EXPECT_NE(log.find("no steerer recorded for 'a.png'"), std::string::npos) << log;
  // A named steerer that differs from the record is warned about.
  ASSERT_EQ(test::RunCommand(mp + " --steerer C4 -o " + dir + "/c4.h5", &log), 0) << log;
  EXPECT_NE(log.find("records the steerer SO2:8 for its descriptor, but --steerer C4 is named"), std::string::npos)
      << log;
  EXPECT_NE(test::RunCommand(mp + " -o " + dir + "/x.h5 --steerer SO2 --steer-subset -1", &log), 0);
  EXPECT_NE(log.find("--steer-subset must be >= 0"), std::string::npos) << log;
  // A bad spec is refused before any pair is matched (no output written).
  EXPECT_NE(test::RunCommand(mp + " -o " + dir + "/x.h5 --steerer " + dir + "/missing.pth", &log), 0);
  EXPECT_NE(log.find("not C4, SO2[:order] or an existing steerer file"), std::string::npos) << log;
  EXPECT_NE(test::RunCommand(mp + " -o " + dir + "/x.h5 --steerer C4:8", &log), 0);
  EXPECT_NE(log.find("C4 has order 4"), std::string::npos) << log;
  EXPECT_FALSE(fs::exists(dir + "/x.h5"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace dedode
