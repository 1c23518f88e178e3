// Full disks: every writer of the commands, on a small tmpfs this test mounts (root only;
// skipped with a message otherwise). Each must stop with one clear error naming its file,
// leave the previous good file as it was and no temporary behind, and a rerun once space
// is freed must resume (extract, match-pairs) or succeed.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

#include <ATen/ATen.h>

#include "dedode/interop/h5_parts.h"
#include "dedode/io/checkpoint.h"
#include "dedode/util/test_util.h"

namespace dedode {
namespace {

namespace fs = std::filesystem;

const char* kFast = " --size 320x240 -n 1500";

class FullDiskShared : public ::testing::Test {
 protected:
  void SetUp() override {
    DEDODE_REQUIRE_SHARED("datasets/photos/train");
    if (geteuid() != 0) GTEST_SKIP() << "needs root to mount a small tmpfs (full-disk tests skipped)";
    root_ = test::TempDir();
    mnt_ = root_ + "/disk";
    fs::create_directories(mnt_);
    std::string log;
    if (test::RunCommand("mount -t tmpfs -o size=3m tmpfs " + mnt_, &log) != 0)
      GTEST_SKIP() << "cannot mount a tmpfs here (" << log << "): full-disk tests skipped";
    mounted_ = true;
    images_ = root_ + "/images";
    fs::create_directories(images_);
    int n = 0;
    for (const auto& e : fs::recursive_directory_iterator(test::Shared("datasets/photos/train")))
      if (e.path().extension() == ".jpg" && n < 8)
        fs::copy_file(e.path(), images_ + "/" + std::to_string(n++) + ".jpg");
    ASSERT_EQ(n, 8);
  }
  void TearDown() override {
    if (mounted_) test::RunCommand("umount " + mnt_, nullptr);
  }
  void Resize(const std::string& size) {
    ASSERT_EQ(test::RunCommand("mount -o remount,size=" + size + " " + mnt_, nullptr), 0);
  }
  // Fills what is left of the disk (so that the next write fails at once).
  void Fill() { test::RunCommand("dd if=/dev/zero of=" + mnt_ + "/fill bs=4k 2>/dev/null", nullptr); }
  void Unfill() { fs::remove(mnt_ + "/fill"); }
  static void ExpectDiskFullError(const std::string& log, const std::string& file) {
    EXPECT_NE(log.find(file), std::string::npos) << log;
    EXPECT_TRUE(log.find("disk full") != std::string::npos || log.find("disk is full") != std::string::npos ||
                log.find("No space") != std::string::npos)
        << log;
  }
  std::string root_, mnt_, images_;
  bool mounted_ = false;
};

TEST_F(FullDiskShared, ExtractAndMatchPairsStopCleanlyAndResume) {
  const std::string cli = test::CliPath(), out = mnt_ + "/features.h5";
  std::ofstream(root_ + "/two.txt") << "0.jpg\n1.jpg\n";
  std::string log;
  ASSERT_EQ(test::RunCommand(cli + " extract " + images_ + " -o " + out + " --image-list " + root_ + "/two.txt" + kFast,
                             &log),
            0)
      << log;
  const std::string before = test::ReadBytes(out);
  // 8 images do not fit in 3 MB: the run stops with the disk full.
  const std::string all = cli + " extract " + images_ + " -o " + out + " --commit-every 1" + kFast;
  EXPECT_NE(test::RunCommand(all, &log), 0) << log;
  ExpectDiskFullError(log, mnt_);
  EXPECT_EQ(test::ReadBytes(out), before);  // the previous good file untouched
  EXPECT_EQ(test::CountTemporaryFiles(mnt_), 0);
  int committed = 0;
  {
    interop::PartedH5Writer probe(out);
    committed = static_cast<int>(probe.done_count());
  }
  EXPECT_GE(committed, 2);
  Resize("64m");
  ASSERT_EQ(test::RunCommand(all, &log), 0) << log;
  EXPECT_NE(
      log.find(std::to_string(8 - committed) + " images extracted, " + std::to_string(committed) + " already there"),
      std::string::npos)
      << log;

  // match-pairs on a full disk, then with space again.
  const std::string m = mnt_ + "/matches.h5";
  const std::string mp = cli + " match-pairs --features " + out + " --pairs exhaustive -o " + m +
                         " --matcher dual-softmax --commit-every 4";
  Fill();
  EXPECT_NE(test::RunCommand(mp, &log), 0) << log;
  ExpectDiskFullError(log, m);
  EXPECT_FALSE(fs::exists(m));
  EXPECT_EQ(test::CountTemporaryFiles(mnt_), 0);
  Unfill();
  ASSERT_EQ(test::RunCommand(mp, &log), 0) << log;
  EXPECT_NE(log.find("28 pairs matched"), std::string::npos) << log;
}

TEST_F(FullDiskShared, MatchOutputsAndCheckpointsKeepThePreviousFile) {
  const std::string cli = test::CliPath();
  const std::string match = cli + " match " + images_ + "/0.jpg " + images_ + "/1.jpg --matcher dual-softmax" + kFast;
  std::string log;
  for (const char* ext : {".json", ".npy", ".txt"}) {
    const std::string file = mnt_ + "/m" + ext;
    ASSERT_EQ(test::RunCommand(match + " -o " + file, &log), 0) << log;
    const std::string before = test::ReadBytes(file);
    Fill();
    EXPECT_NE(test::RunCommand(match + " --threshold 0.001 -o " + file, &log), 0) << log;
    ExpectDiskFullError(log, file);
    EXPECT_EQ(test::ReadBytes(file), before) << ext;
    EXPECT_EQ(test::CountTemporaryFiles(mnt_), 0) << ext;
    Unfill();
  }
  const std::string png = mnt_ + "/m.png";
  ASSERT_EQ(test::RunCommand(match + " --viz " + png, &log), 0) << log;
  const std::string before = test::ReadBytes(png);
  Fill();
  EXPECT_NE(test::RunCommand(match + " --viz " + png, &log), 0) << log;
  ExpectDiskFullError(log, png);
  EXPECT_EQ(test::ReadBytes(png), before);
  EXPECT_EQ(test::CountTemporaryFiles(mnt_), 0);
  Unfill();
  // Checkpoints (.pth through the zip writer, as the trainer and exports write them).
  const std::string pth = mnt_ + "/w.pth";
  io::StateDict small;
  small.entries.push_back({"w", at::ones({16})});
  io::SaveStateDict(small, pth);
  const std::string good = test::ReadBytes(pth);
  io::StateDict big;
  big.entries.push_back({"w", at::ones({4 << 20})});  // 16 MB on a 3 MB disk
  try {
    io::SaveStateDict(big, pth);
    ADD_FAILURE() << "a 16 MB checkpoint was written to a 3 MB disk";
  } catch (const std::exception& e) {
    ExpectDiskFullError(e.what(), pth);
    EXPECT_NE(std::string(e.what()).find("not saved"), std::string::npos) << e.what();
  }
  EXPECT_EQ(test::ReadBytes(pth), good);
  EXPECT_EQ(test::CountTemporaryFiles(mnt_), 0);
}

// `dedode merge` (shards joined into one features.h5) and `dedode colmap` (the COLMAP
// database) on a full disk, part-way through and from the first write: one error naming
// the output, the previous output unchanged, no temporary; with space again both succeed.
TEST_F(FullDiskShared, MergeAndColmapDatabaseKeepThePreviousFile) {
  const std::string cli = test::CliPath();
  std::string log;
  for (int k = 1; k <= 2; ++k)
    ASSERT_EQ(test::RunCommand(cli + " extract " + images_ + " -o " + root_ + "/f" + std::to_string(k) +
                                   ".h5 --shard " + std::to_string(k) + "/2" + kFast,
                               &log),
              0)
        << log;
  const std::string merged = mnt_ + "/features.h5";
  const std::string merge = cli + " merge " + root_ + "/f1.h5 " + root_ + "/f2.h5 -o " + merged;
  std::ofstream(root_ + "/one.txt") << "0.jpg\n";
  ASSERT_EQ(test::RunCommand(
                cli + " extract " + images_ + " -o " + merged + " --image-list " + root_ + "/one.txt" + kFast, &log),
            0)
      << log;
  const std::string before = test::ReadBytes(merged);
  // The 8 images (~6 MB) do not fit in 3 MB: the copy fails part-way; then a full disk
  // refuses the first write.
  // The same for the merge that extends its first input (a byte copy of it, then the
  // others' groups): part-way through the groups, and at the copy itself.
  const std::string extend = cli + " merge " + merged + " " + root_ + "/f1.h5 " + root_ + "/f2.h5 -o " + merged;
  for (const bool filled : {false, true}) {
    if (filled) Fill();
    for (const std::string& cmd : {merge, extend}) {
      EXPECT_NE(test::RunCommand(cmd + " --keep-first", &log), 0) << log;
      ExpectDiskFullError(log, merged);
      EXPECT_EQ(test::ReadBytes(merged), before) << "filled " << filled << ": " << cmd;
      EXPECT_EQ(test::CountTemporaryFiles(mnt_), 0) << "filled " << filled << ": " << cmd;
    }
    if (filled) Unfill();
  }
  Resize("64m");
  fs::remove(merged);
  ASSERT_EQ(test::RunCommand(merge, &log), 0) << log;
  EXPECT_NE(log.find("8 groups from 2 files"), std::string::npos) << log;

  const std::string matches = root_ + "/matches.h5", db = mnt_ + "/database.db";
  ASSERT_EQ(test::RunCommand(cli + " match-pairs --features " + merged + " --pairs exhaustive -o " + matches +
                                 " --matcher dual-softmax",
                             &log),
            0)
      << log;
  const std::string colmap = cli + " colmap --features " + merged + " --matches " + matches + " --database " + db;
  ASSERT_EQ(test::RunCommand(colmap, &log), 0) << log;
  const std::string db_before = test::ReadBytes(db);
  Fill();
  EXPECT_NE(test::RunCommand(colmap + " --overwrite", &log), 0) << log;
  ExpectDiskFullError(log, db);
  EXPECT_EQ(test::ReadBytes(db), db_before);
  EXPECT_EQ(test::CountTemporaryFiles(mnt_), 0);
  Unfill();
  ASSERT_EQ(test::RunCommand(colmap + " --overwrite", &log), 0) << log;
  EXPECT_NE(log.find("8 images, 8 cameras"), std::string::npos) << log;
  EXPECT_NE(log.find("28 pairs"), std::string::npos) << log;
}

}  // namespace
}  // namespace dedode
