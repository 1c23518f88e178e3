// Crash-safe file replacement: write to a temporary name next to the target, then
// CommitFile makes the bytes durable (fsync) and renames them over the target (atomic on
// POSIX file systems), then syncs the folder so the rename itself survives a power cut.
// A reader therefore sees either the old file or the new one, never a half-written file.
#pragma once

#include <string>

namespace dedode::util {

// "<path>.tmp-<pid>": a temporary name in the target's folder (same file system, so the
// rename is atomic) that two processes never share.
std::string TemporaryPathFor(const std::string& path);

// fsync(tmp), rename(tmp, path), fsync(folder of path). Throws std::runtime_error naming
// both paths when a step fails (the temporary file is then removed).
void CommitFile(const std::string& tmp, const std::string& path);

// Writes `bytes` to TemporaryPathFor(path) and commits it (CommitFile): a crash leaves
// either the previous file or the new one. Throws naming `path`.
void WriteFileAtomically(const std::string& path, const std::string& bytes);

// "write failed: <strerror(err)>", plus a hint for a full disk or quota (ENOSPC, EDQUOT).
std::string WriteErrorText(int err);

// An exclusive advisory lock (flock) on "<path>.lock", held while the object lives, so two
// processes never write the same output. Throws std::runtime_error when another process
// holds it (the message names the lock file). The (empty) lock file is left in place.
class FileLock {
 public:
  explicit FileLock(const std::string& path);
  ~FileLock();
  FileLock(const FileLock&) = delete;
  FileLock& operator=(const FileLock&) = delete;

 private:
  int fd_ = -1;
  std::string lock_path_;
};

}  // namespace dedode::util
