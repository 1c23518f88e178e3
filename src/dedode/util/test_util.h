// Helpers shared by the tests: fixture paths (../shared next to the checkout, or
// $DEDODE_SHARED_DIR), temporary directories, and tensor comparisons.
#pragma once

#include <ATen/core/Tensor.h>

#include <gtest/gtest.h>

#include <cstdint>
#include <exception>
#include <functional>
#include <initializer_list>
#include <string>
#include <typeinfo>
#include <utility>
#include <vector>

#include "dedode/io/colmap_model.h"

namespace dedode::test {

// <shared>/fixtures/reference/<name>; fails the test (throws) if the file is missing.
std::string Reference(const std::string& name);
// <shared>/<relative>
std::string Shared(const std::string& relative);
// Whether <shared>/<relative> exists (a file or a folder).
bool HaveShared(const std::string& relative);
// Whether /usr/bin/python3 runs and imports `modules` (a Python import list, e.g.
// "numpy" or "torch, h5py"); the answer is cached per list.
bool HavePython(const std::string& modules);
// The repository's own test data: <source>/src/dedode/<relative> (e.g.
// "train/testdata/descriptor_loss/depth_grid.npy"); fails (throws) if missing.
std::string TestData(const std::string& relative);
// A fresh empty directory under the system temp dir, unique per call; removed with its
// contents when the test process exits, kept when a test failed or DEDODE_KEEP_TEST_DIRS=1.
std::string TempDir();
// Path of the dedode CLI binary built with the tests.
std::string CliPath();
// Runs a shell command, returns its exit status; stdout+stderr go to *output if given.
int RunCommand(const std::string& command, std::string* output = nullptr);
// Starts `command` through /bin/sh in a process of its own (`exec`, so signals sent to the
// pid reach the command; not a shell background job, which would ignore SIGINT), with
// stdout and stderr in `log`. Returns the pid (reap it with waitpid).
int SpawnShell(const std::string& command, const std::string& log);
// Files under `dir` (recursively) whose name holds ".tmp": what an interrupted or failed
// writer must not leave behind (util/atomic_file.h temporaries, uncommitted h5 parts).
// 0 when `dir` does not exist.
int CountTemporaryFiles(const std::string& dir);
// Max |a - b| over all elements (after converting both to double).
double MaxAbsDiff(const at::Tensor& a, const at::Tensor& b);
// Whole file as bytes / write bytes.
std::string ReadBytes(const std::string& path);
void WriteBytes(const std::string& path, const std::string& bytes);

// Runs `f` in a forked child process and reports what happened: whether it threw (and
// the message), the growth of the child's peak resident memory over its resident memory
// at the start (MiB), and the signal that killed it (0 if none). For hostile-input tests:
// a crash or an allocation is contained and measured.
struct IsolatedRun {
  bool threw = false;
  std::string message;
  double rss_growth_mib = 0;
  int signal = 0;
  double seconds = 0;
};
IsolatedRun RunIsolated(const std::function<void()>& f);

// Runs f, which must throw an exception of type E (or derived from it) whose message
// contains every needle; another exception type, or none, fails the test.
template <typename E, typename F>
void ExpectError(F&& f, std::initializer_list<const char*> needles) {
  const char* first = needles.size() ? *needles.begin() : "";
  try {
    f();
    ADD_FAILURE() << "no exception; expected " << typeid(E).name() << " mentioning '" << first << "'";
  } catch (const E& e) {
    for (const char* n : needles) EXPECT_NE(std::string(e.what()).find(n), std::string::npos) << e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "expected " << typeid(E).name() << " mentioning '" << first << "', got " << typeid(e).name()
                  << ": " << e.what();
  }
}

// A small COLMAP model with two camera models, an image without keypoints, ids out of
// order, a name with a folder and extreme values (colmap_model and prior_detections tests).
io::ColmapModel SampleColmapModel();

// Sets an environment variable for one scope and restores (or unsets) it after.
class ScopedEnv {
 public:
  ScopedEnv(const char* name, const std::string& value);
  ~ScopedEnv();
  ScopedEnv(const ScopedEnv&) = delete;
  ScopedEnv& operator=(const ScopedEnv&) = delete;

 private:
  const char* name_;
  std::string old_;
  bool had_ = false;
};

// Crafting pickles and torch.save archives by hand (checkpoint, pickle and hostile-input tests).
std::string U32(uint32_t v);                      // little-endian 4 bytes
std::string BinUnicode(const std::string& text);  // pickle BINUNICODE opcode with its text
// A torch.save-style zip: archive/data.pkl = `pkl`, archive/data/<name> = bytes for each
// record, and archive/version ("3") unless `with_version` is false.
void WriteTorchArchive(const std::string& path, const std::string& pkl,
                       const std::vector<std::pair<std::string, std::string>>& records = {}, bool with_version = true);

}  // namespace dedode::test

// First statement of a TEST / TEST_F body, or of a fixture's SetUp / SetUpTestSuite, that
// reads <shared>/<relative>: when that is missing the test skips with one line naming the
// path. Such tests live in suites named *Shared (the CTest label "shared"). In
// googletest 1.12 a skip in SetUpTestSuite does not skip the suite's tests: put it in
// SetUp too.
#define DEDODE_REQUIRE_SHARED(relative)                                                                  \
  do {                                                                                                   \
    if (!::dedode::test::HaveShared(relative))                                                           \
      GTEST_SKIP() << "needs " << ::dedode::test::Shared(relative)                                       \
                   << " (the shared data: ../shared next to the checkout or $DEDODE_SHARED_DIR; README " \
                      "'Shared data')";                                                                  \
  } while (false)

// Before the part of a test that runs /usr/bin/python3 importing `modules` (see
// HavePython): without them the test skips (from there on) with one line saying what is
// missing.
#define DEDODE_REQUIRE_PYTHON(modules)                                                       \
  do {                                                                                       \
    if (!::dedode::test::HavePython(modules))                                                \
      GTEST_SKIP() << "needs /usr/bin/python3 with " << (modules)                            \
                   << " (Debian's python3-numpy / -torch / -h5py: scripts/install_deps.sh)"; \
  } while (false)
