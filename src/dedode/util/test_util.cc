#include "dedode/util/test_util.h"

#include <ATen/ATen.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "dedode/test_paths.h"

namespace dedode::test {

std::string Shared(const std::string& relative) {
  const char* env = std::getenv("DEDODE_SHARED_DIR");
  const std::string root = env && *env ? env : DEDODE_SHARED_DIR;
  return root + "/" + relative;
}

std::string Reference(const std::string& name) {
  const std::string p = Shared("fixtures/reference/" + name);
  if (!std::filesystem::exists(p))
    throw std::runtime_error("fixture missing: " + p + " (set DEDODE_SHARED_DIR to the shared/ folder)");
  return p;
}

std::string TempDir() {
  static std::atomic<int> counter{0};
  const auto p = std::filesystem::temp_directory_path() /
                 ("dedode_test_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  return p.string();
}

std::string CliPath() { return DEDODE_CLI_PATH; }

int RunCommand(const std::string& command, std::string* output) {
  const std::string full = command + " 2>&1";
  FILE* pipe = popen(full.c_str(), "r");
  if (!pipe) throw std::runtime_error("popen failed for: " + command);
  std::string out;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof buf, pipe)) > 0) out.append(buf, n);
  const int status = pclose(pipe);
  if (output) *output = out;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

double MaxAbsDiff(const at::Tensor& a, const at::Tensor& b) {
  if (!a.sizes().equals(b.sizes())) throw std::runtime_error("MaxAbsDiff: shape mismatch");
  return (a.to(at::kCPU, at::kDouble) - b.to(at::kCPU, at::kDouble)).abs().max().item<double>();
}

std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

void WriteBytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out << bytes;
  if (!out) throw std::runtime_error("cannot write " + path);
}

}  // namespace dedode::test
