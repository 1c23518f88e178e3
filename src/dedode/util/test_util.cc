#include "dedode/util/test_util.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <ATen/ATen.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <system_error>
#include <vector>

#include <gtest/gtest.h>

#include "dedode/geometry/rotation.h"
#include "dedode/io/zip_archive.h"
#include "dedode/test_paths.h"

namespace dedode::test {

std::string Shared(const std::string& relative) {
  const char* env = std::getenv("DEDODE_SHARED_DIR");
  const std::string root = env && *env ? env : DEDODE_SHARED_DIR;
  return root + "/" + relative;
}

bool HaveShared(const std::string& relative) {
  std::error_code ec;
  return std::filesystem::exists(Shared(relative), ec);
}

bool HavePython(const std::string& modules) {
  static std::map<std::string, bool> cache;
  const auto it = cache.find(modules);
  if (it != cache.end()) return it->second;
  const bool ok = std::filesystem::exists("/usr/bin/python3") &&
                  RunCommand("/usr/bin/python3 -c 'import " + modules + "' > /dev/null 2>&1") == 0;
  cache[modules] = ok;
  return ok;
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

namespace {

// The directories TempDir made in this process, removed when it exits (atexit, so before
// GoogleTest's own statics go) unless a test failed or DEDODE_KEEP_TEST_DIRS is set; forked
// children that exit() do not remove their parent's directories.
struct TempDirRegistry {
  std::mutex mutex;
  std::vector<std::filesystem::path> dirs;
  pid_t owner = ::getpid();
  bool hooked = false;  // RemoveTempDirs registered with atexit
};

TempDirRegistry& Registry() {
  static auto* registry = new TempDirRegistry;  // never destroyed: the atexit hook reads it
  return *registry;
}

void RemoveTempDirs() {
  TempDirRegistry& r = Registry();
  std::lock_guard<std::mutex> lock(r.mutex);
  if (::getpid() != r.owner || r.dirs.empty()) return;
  const char* keep = std::getenv("DEDODE_KEEP_TEST_DIRS");
  const ::testing::UnitTest* unit = ::testing::UnitTest::GetInstance();
  if ((keep && *keep && std::string(keep) != "0") || (unit && unit->Failed())) {
    std::fprintf(stderr, "kept %zu test directories (e.g. %s)\n", r.dirs.size(), r.dirs.back().c_str());
    return;
  }
  for (const auto& d : r.dirs) {
    std::error_code ec;
    std::filesystem::remove_all(d, ec);
  }
  r.dirs.clear();
}

}  // namespace

std::string TempDir() {
  static std::atomic<int> counter{0};
  const auto p = std::filesystem::temp_directory_path() /
                 ("dedode_test_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  TempDirRegistry& r = Registry();
  std::lock_guard<std::mutex> lock(r.mutex);
  if (r.owner != ::getpid()) return p.string();  // a forked child: its parent's list is not its own
  if (!r.hooked) r.hooked = std::atexit(RemoveTempDirs) == 0;
  r.dirs.push_back(p);
  return p.string();
}

std::string CliPath() { return DEDODE_CLI_PATH; }

int SpawnShell(const std::string& command, const std::string& log) {
  const pid_t pid = fork();
  if (pid == 0) {
    signal(SIGINT, SIG_DFL);
    execl("/bin/sh", "sh", "-c", ("exec " + command + " > " + log + " 2>&1").c_str(), nullptr);
    _exit(127);
  }
  return pid;
}

int CountTemporaryFiles(const std::string& dir) {
  namespace fs = std::filesystem;
  int n = 0;
  std::error_code ec;
  if (fs::is_directory(dir, ec))
    for (const auto& e : fs::recursive_directory_iterator(dir))
      n += e.path().filename().string().find(".tmp") != std::string::npos;
  return n;
}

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

io::ColmapModel SampleColmapModel() {
  using namespace io;
  ColmapModel m;
  m.cameras[1] = {1, "PINHOLE", 640, 480, {500.5, 501.25, 320.125, 239.875}};
  m.cameras[3] = {3, "SIMPLE_RADIAL", 1024, 768, {800.0, 512.0, 384.0, -0.0123456789012345}};
  ColmapImage a;
  a.id = 2;
  a.qvec = {0.5, 0.5, -0.5, 0.5};
  a.tvec = {0.1, -2.5, 3e-7};
  a.camera_id = 1;
  a.name = "a.jpg";
  a.points2D = {{10.5, 20.25, 1}, {11.0, 0.1, -1}, {600.75, 470.5, 4}};
  ColmapImage b;
  b.id = 9;
  b.qvec = geometry::RotationToQvec(geometry::QvecToRotation({0.9, 0.1, 0.2, 0.3}));
  b.tvec = {1.0 / 3, 2e10, -7};
  b.camera_id = 3;
  b.name = "sub/b.jpg";
  b.points2D = {{1.0 / 3, 2.0 / 3, 4}, {5, 6, 7}};
  ColmapImage c;  // no keypoints: an empty POINTS2D line
  c.id = 5;
  c.camera_id = 1;
  c.name = "x/c.jpg";
  m.images[a.id] = a;
  m.images[b.id] = b;
  m.images[c.id] = c;
  ColmapPoint3D p1{1, {1, 2, 3}, {255, 0, 17}, 0.5, {{2, 0}}};
  ColmapPoint3D p4{4, {-1e-3, 1e5, 0.1}, {1, 2, 3}, 1.25, {{2, 2}, {9, 0}}};
  ColmapPoint3D p7{7, {0.1, 0.2, 0.3}, {9, 8, 7}, 0.0, {{9, 1}}};
  for (const auto& p : {p1, p4, p7}) m.points3D[p.id] = p;
  return m;
}

ScopedEnv::ScopedEnv(const char* name, const std::string& value) : name_(name) {
  if (const char* old = std::getenv(name)) old_ = old, had_ = true;
  setenv(name, value.c_str(), 1);
}

ScopedEnv::~ScopedEnv() { had_ ? setenv(name_, old_.c_str(), 1) : unsetenv(name_); }

std::string U32(uint32_t v) {
  std::string out;
  for (int k = 0; k < 4; ++k) out.push_back(char((v >> (8 * k)) & 0xFF));
  return out;
}

std::string BinUnicode(const std::string& text) { return "X" + U32(uint32_t(text.size())) + text; }

void WriteTorchArchive(const std::string& path, const std::string& pkl,
                       const std::vector<std::pair<std::string, std::string>>& records, bool with_version) {
  io::ZipWriter w(path);
  w.Add("archive/data.pkl", pkl);
  for (const auto& [name, data] : records) w.Add("archive/data/" + name, data);
  if (with_version) w.Add("archive/version", std::string("3\n"));
  w.Finish();
}

}  // namespace dedode::test
