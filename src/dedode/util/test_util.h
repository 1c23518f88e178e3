// Helpers shared by the tests: fixture paths (../shared next to the checkout, or
// $DEDODE_SHARED_DIR), temporary directories, and tensor comparisons.
#pragma once

#include <ATen/core/Tensor.h>

#include <functional>
#include <string>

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

}  // namespace dedode::test
