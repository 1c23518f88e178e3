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
#include <utility>
#include <vector>

#include "dedode/io/colmap_model.h"

namespace dedode::test {

// <shared>/fixtures/reference/<name>; fails the test (throws) if the file is missing.
std::string Reference(const std::string& name);
// <shared>/<relative>
std::string Shared(const std::string& relative);
// The repository's own test data: <source>/src/dedode/<relative> (e.g.
// "train/testdata/descriptor_loss/depth_grid.npy"); fails (throws) if missing.
std::string TestData(const std::string& relative);
// A fresh empty directory under the system temp dir, unique per call.
std::string TempDir();
// Path of the dedode CLI binary built with the tests.
std::string CliPath();
// Runs a shell command, returns its exit status; stdout+stderr go to *output if given.
int RunCommand(const std::string& command, std::string* output = nullptr);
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

// Runs f, which must throw std::exception whose message contains every needle.
template <typename F>
void ExpectError(F&& f, std::initializer_list<const char*> needles) {
  try {
    f();
    ADD_FAILURE() << "no exception; expected one mentioning '" << *needles.begin() << "'";
  } catch (const std::exception& e) {
    for (const char* n : needles) EXPECT_NE(std::string(e.what()).find(n), std::string::npos) << e.what();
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
