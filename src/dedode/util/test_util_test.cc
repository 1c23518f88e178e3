#include "dedode/util/test_util.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

namespace dedode::test {
namespace {

// Run by TempDirIsRemovedWhenTheProcessExits in a child process (and harmless on its own):
// makes two directories with a file each.
TEST(TestUtil, MakesTempDirs) {
  for (int i = 0; i < 2; ++i) {
    const std::string d = TempDir();
    std::ofstream(d + "/f.txt") << "x";
    EXPECT_TRUE(std::filesystem::exists(d + "/f.txt"));
  }
}

TEST(TestUtil, TempDirIsRemovedWhenTheProcessExits) {
  namespace fs = std::filesystem;
  const std::string tmp = TempDir();
  const std::string self = fs::read_symlink("/proc/self/exe").string();
  const std::string run =
      "env -u DEDODE_KEEP_TEST_DIRS TMPDIR=" + tmp + " " + self + " --gtest_filter=TestUtil.MakesTempDirs";
  std::string out;
  ASSERT_EQ(RunCommand(run, &out), 0) << out;
  EXPECT_TRUE(fs::is_empty(tmp)) << "left behind in " << tmp;
  ASSERT_EQ(
      RunCommand("env DEDODE_KEEP_TEST_DIRS=1 TMPDIR=" + tmp + " " + self + " --gtest_filter=TestUtil.MakesTempDirs",
                 &out),
      0)
      << out;
  int kept = 0;
  for (const auto& e : fs::directory_iterator(tmp)) kept += fs::exists(e.path() / "f.txt");
  EXPECT_EQ(kept, 2) << "DEDODE_KEEP_TEST_DIRS=1 keeps them";
}

}  // namespace
}  // namespace dedode::test
