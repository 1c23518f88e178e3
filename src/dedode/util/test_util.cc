#include "dedode/util/test_util.h"

#include <sys/wait.h>
#include <unistd.h>

#include <ATen/ATen.h>

#include <atomic>
#include <chrono>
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

std::string TestData(const std::string& relative) {
  const std::string p = std::string(DEDODE_SOURCE_DIR) + "/src/dedode/" + relative;
  if (!std::filesystem::exists(p)) throw std::runtime_error("test data missing: " + p);
  return p;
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

namespace {

// VmRSS / VmHWM of this process in KiB.
int64_t StatusKiB(const char* field) {
  std::ifstream f("/proc/self/status");
  std::string line;
  const std::string key = std::string(field) + ":";
  while (std::getline(f, line))
    if (line.rfind(key, 0) == 0) return std::stoll(line.substr(key.size()));
  return -1;
}

}  // namespace

IsolatedRun RunIsolated(const std::function<void()>& f) {
  int fds[2];
  if (pipe(fds) != 0) throw std::runtime_error("RunIsolated: pipe failed");
  const auto t0 = std::chrono::steady_clock::now();
  const pid_t pid = fork();
  if (pid < 0) throw std::runtime_error("RunIsolated: fork failed");
  if (pid == 0) {
    close(fds[0]);
    // Reset the peak to the current resident size, so the growth is this case's alone.
    { std::ofstream("/proc/self/clear_refs") << "5"; }
    const int64_t start = StatusKiB("VmRSS");
    std::string msg;
    char threw = 0;
    try {
      f();
    } catch (const std::exception& e) {
      threw = 1;
      msg = e.what();
    } catch (...) {
      threw = 1;
      msg = "(non-standard exception)";
    }
    const int64_t peak = StatusKiB("VmHWM");
    const std::string out = std::string(1, threw) + std::to_string(peak - start) + "\n" + msg;
    size_t off = 0;
    while (off < out.size()) {
      const ssize_t n = write(fds[1], out.data() + off, out.size() - off);
      if (n <= 0) break;
      off += size_t(n);
    }
    close(fds[1]);
    _exit(0);
  }
  close(fds[1]);
  std::string got;
  char buf[4096];
  ssize_t n;
  while ((n = read(fds[0], buf, sizeof buf)) > 0) got.append(buf, size_t(n));
  close(fds[0]);
  int status = 0;
  waitpid(pid, &status, 0);
  IsolatedRun r;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (WIFSIGNALED(status)) r.signal = WTERMSIG(status);
  if (!got.empty()) {
    r.threw = got[0] == 1;
    const size_t nl = got.find('\n');
    r.rss_growth_mib = double(std::stoll(got.substr(1, nl - 1))) / 1024.0;
    r.message = got.substr(nl + 1);
  }
  return r;
}

}  // namespace dedode::test
