#include "dedode/io/h5_probe.h"

#include <hdf5.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <mutex>
#include <set>
#include <string>
#include <stdexcept>
#include <thread>
#include <tuple>

#include "dedode/util/crash_signals.h"

namespace dedode::io {
namespace {

constexpr int kWalked = 0;       // the child walked the whole file
constexpr int kHdf5Error = 3;    // libhdf5 reported an error (the caller's open reports it properly)
constexpr int kProbeFailed = 4;  // the child could not start its walk (fork-side problem)

// Touches what reading an object makes libhdf5 decode: its attributes (name, space, type)
// and, for datasets, the dataspace, datatype and creation properties (chunk and filter
// messages).
herr_t ProbeAttribute(hid_t loc, const char* name, const H5A_info_t*, void*) {
  const hid_t a = H5Aopen(loc, name, H5P_DEFAULT);
  if (a < 0) return -1;
  const hid_t space = H5Aget_space(a), type = H5Aget_type(a);
  if (space >= 0) H5Sclose(space);
  if (type >= 0) H5Tclose(type);
  H5Aclose(a);
  return 0;
}

// A link of a group, soft and external ones included (their targets are not followed).
herr_t ProbeLink(hid_t group, const char* name, const H5L_info_t* info, void*) {
  if (info->type == H5L_TYPE_SOFT || info->type == H5L_TYPE_EXTERNAL) {
    char buf[256];
    H5Lget_val(group, name, buf, sizeof buf, H5P_DEFAULT);
  }
  return H5Lexists(group, name, H5P_DEFAULT) < 0 ? -1 : 0;
}

// One object of the visit. Errors are recorded in *failed and the visit goes on (returning
// 0), so that every object and link after a failing one is probed too: the parent's own
// reads may get past an error that would have ended the visit.
herr_t ProbeObject(hid_t obj, const char* name, const H5O_info_t* info, void* failed) {
  bool& error = *static_cast<bool*>(failed);
  if (info->type == H5O_TYPE_DATASET) {
    const hid_t ds = H5Dopen2(obj, name, H5P_DEFAULT);
    if (ds < 0) {
      error = true;
      return 0;
    }
    const hid_t space = H5Dget_space(ds), type = H5Dget_type(ds), dcpl = H5Dget_create_plist(ds);
    if (space >= 0) {
      hsize_t dims[H5S_MAX_RANK];
      H5Sget_simple_extent_dims(space, dims, nullptr);
      H5Sclose(space);
    }
    if (type >= 0) H5Tclose(type);
    if (dcpl >= 0) H5Pclose(dcpl);
    // Its attributes through the open dataset: a second H5Oopen of it cost ~15% of a walk.
    if (H5Aiterate2(ds, H5_INDEX_NAME, H5_ITER_NATIVE, nullptr, ProbeAttribute, nullptr) < 0) error = true;
    H5Dclose(ds);
    return 0;
  }
  const hid_t o = H5Oopen(obj, name, H5P_DEFAULT);
  if (o < 0) {
    error = true;
    return 0;
  }
  // A group's links here, once per group as the visit reaches each group once: a separate
  // H5Lvisit of the file cost ~25% of the walk (full path names, its own visited set).
  if (info->type == H5O_TYPE_GROUP && H5Literate(o, H5_INDEX_NAME, H5_ITER_NATIVE, nullptr, ProbeLink, nullptr) < 0)
    error = true;
  if (H5Aiterate2(o, H5_INDEX_NAME, H5_ITER_NATIVE, nullptr, ProbeAttribute, nullptr) < 0) error = true;
  H5Oclose(o);
  return 0;
}

[[noreturn]] void Walk(const std::string& path) {
  util::ResetCrashSignalsInChild();  // a crash here ends the child by its signal
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) _exit(kHdf5Error);
  bool failed = false;
  const bool ok = H5Ovisit2(f, H5_INDEX_NAME, H5_ITER_NATIVE, ProbeObject, &failed, H5O_INFO_BASIC) >= 0 && !failed;
  _exit(ok ? kWalked : kHdf5Error);  // no atexit handlers, no flushes of the parent's buffers
}

using Key = std::tuple<std::string, off_t, int64_t, int64_t>;  // path, size, mtime (s, ns)

bool KeyOf(const std::string& path, Key* key) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) return false;
  *key = std::make_tuple(path, st.st_size, int64_t(st.st_mtim.tv_sec), int64_t(st.st_mtim.tv_nsec));
  return true;
}

std::mutex& ProbeMutex() {
  static std::mutex mu;
  return mu;
}
// Bounded: a process that opens endless new files (a fuzzer) forgets the whole set at 65,536.
std::set<Key>& Probed() {
  static std::set<Key> probed;
  if (probed.size() > 65536) probed.clear();
  return probed;
}

}  // namespace

void H5ProbeOptions::Check() const {
  if (!(timeout_s > 0))
    throw std::invalid_argument("H5ProbeOptions: timeout_s must be > 0, got " + std::to_string(timeout_s));
}

void MarkH5FileProbed(const std::string& path) noexcept {
  try {
    Key key;
    if (!KeyOf(path, &key)) return;
    std::lock_guard<std::mutex> lock(ProbeMutex());
    Probed().insert(key);
  } catch (...) {}
}

void ProbeH5File(const std::string& path, const H5ProbeOptions& options) {
  options.Check();
  Key key;
  if (!KeyOf(path, &key)) return;                  // the caller reports a missing file
  std::lock_guard<std::mutex> lock(ProbeMutex());  // one probe at a time
  std::set<Key>& probed = Probed();
  if (probed.count(key)) return;
  const pid_t pid = fork();
  if (pid < 0) throw std::runtime_error(path + ": cannot check the HDF5 file (fork: " + std::strerror(errno) + ")");
  if (pid == 0) {
    try {
      Walk(path);
    } catch (...) {
      _exit(kProbeFailed);
    }
  }
  const auto start = std::chrono::steady_clock::now();
  int status = 0;
  for (;;) {
    const pid_t r = waitpid(pid, &status, WNOHANG);
    if (r == pid) break;
    if (r < 0 && errno != EINTR) throw std::runtime_error(path + ": cannot check the HDF5 file (waitpid failed)");
    if (std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() > options.timeout_s) {
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
      throw std::runtime_error(path + ": reading the HDF5 file's metadata took more than " +
                               std::to_string(int(options.timeout_s)) + " s (corrupt or hostile file?); refused");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  if (WIFSIGNALED(status))
    throw std::runtime_error(path + ": corrupt HDF5 file: libhdf5 crashed reading its metadata (signal " +
                             std::to_string(WTERMSIG(status)) + ", " + strsignal(WTERMSIG(status)) +
                             "); refused rather than read in this process");
  const int code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  if (code != kWalked && code != kHdf5Error)
    throw std::runtime_error(path + ": corrupt HDF5 file: the metadata check ended with exit code " +
                             std::to_string(code) + "; refused");
  probed.insert(key);
}

}  // namespace dedode::io
