#include "dedode/util/atomic_file.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <stdexcept>

namespace dedode::util {
namespace {

void SyncPath(const std::string& path, int flags, const std::string& what) {
  const int fd = ::open(path.c_str(), flags | O_CLOEXEC);
  if (fd < 0) throw std::runtime_error(what + " '" + path + "': cannot open for fsync: " + std::strerror(errno));
  const int rc = ::fsync(fd);
  const int err = errno;
  ::close(fd);
  // Some file systems (e.g. certain network mounts) refuse fsync on folders; the rename
  // is still atomic there, only its durability is the file system's business.
  if (rc != 0 && !(err == EINVAL && (flags & O_DIRECTORY)))
    throw std::runtime_error(what + " '" + path + "': fsync failed: " + std::strerror(err));
}

}  // namespace

std::string TemporaryPathFor(const std::string& path) { return path + ".tmp-" + std::to_string(::getpid()); }

void CommitFile(const std::string& tmp, const std::string& path) {
  namespace fs = std::filesystem;
  try {
    SyncPath(tmp, O_RDONLY, "temporary file");
    std::error_code ec;
    fs::rename(tmp, path, ec);
    if (ec) throw std::runtime_error("renaming '" + tmp + "' to '" + path + "' failed: " + ec.message());
    fs::path dir = fs::path(path).parent_path();
    SyncPath(dir.empty() ? std::string(".") : dir.string(), O_RDONLY | O_DIRECTORY, "folder");
  } catch (...) {
    std::error_code ec;
    fs::remove(tmp, ec);
    throw;
  }
}

void WriteFileAtomically(const std::string& path, const std::string& bytes) {
  const std::string tmp = TemporaryPathFor(path);
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666);
  if (fd < 0) throw std::runtime_error(path + ": cannot open '" + tmp + "' for writing: " + std::strerror(errno));
  size_t done = 0;
  int err = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      err = errno;
      break;
    }
    done += size_t(n);
  }
  if (::close(fd) != 0 && !err) err = errno;
  if (err) {
    std::error_code ec;
    std::filesystem::remove(tmp, ec);
    throw std::runtime_error(path + ": " + WriteErrorText(err) + "; the previous file (if any) is unchanged");
  }
  CommitFile(tmp, path);
}

std::string WriteErrorText(int err) {
  std::string s = std::string("write failed: ") + std::strerror(err);
  if (err == ENOSPC || err == EDQUOT) s += " (disk full: free space and run again)";
  return s;
}

FileLock::FileLock(const std::string& path) : lock_path_(path + ".lock") {
  fd_ = ::open(lock_path_.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0) throw std::runtime_error("cannot create lock file '" + lock_path_ + "': " + std::strerror(errno));
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const int err = errno;
    ::close(fd_);
    fd_ = -1;
    if (err == EWOULDBLOCK)
      throw std::runtime_error("'" + path + "' is being written by another process (lock '" + lock_path_ +
                               "' is held)");
    throw std::runtime_error("cannot lock '" + lock_path_ + "': " + std::strerror(err));
  }
}

FileLock::~FileLock() {
  // The lock file stays: removing it would let a process that opened the old file and one
  // that creates a new one both hold "the" lock.
  if (fd_ >= 0) ::close(fd_);
}

}  // namespace dedode::util
