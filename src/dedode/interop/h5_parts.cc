#include "dedode/interop/h5_parts.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <map>
#include <stdexcept>

#ifdef __linux__
#include <linux/fs.h>
#include <sys/ioctl.h>
#endif

#include "dedode/io/h5_probe.h"
#include "dedode/util/atomic_file.h"
#include "dedode/util/crash_signals.h"
#include "dedode/util/fnv1a.h"

namespace dedode::interop {
namespace fs = std::filesystem;
namespace {

// Part number of "part-NNNNNN.h5", or -1 for any other name.
int PartNumber(const std::string& file) {
  int n = -1;
  char tail[4] = {0};
  if (std::sscanf(file.c_str(), "part-%6d.h5%3s", &n, tail) != 1 || n < 0) return -1;
  char expected[32];
  std::snprintf(expected, sizeof expected, "part-%06d.h5", n);
  return file == expected ? n : -1;
}

}  // namespace

PartedH5Writer::PartedH5Writer(const std::string& output)
    : output_(output), parts_dir_(output + ".parts"), lock_(output) {
  // A final merge killed part-way leaves OUTPUT.tmp-PID (as large as OUTPUT): we hold the
  // lock, so no live process is writing it.
  {
    const fs::path out_path(output_);
    const fs::path dir = out_path.has_parent_path() ? out_path.parent_path() : fs::path(".");
    const std::string prefix = out_path.filename().string() + ".tmp-";
    std::error_code ec;
    for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
      const std::string name = it->path().filename().string();
      if (name.size() > prefix.size() && name.compare(0, prefix.size(), prefix) == 0 &&
          name.find_first_not_of("0123456789", prefix.size()) == std::string::npos) {
        std::error_code rm;
        fs::remove(it->path(), rm);
      }
    }
  }
  if (fs::exists(output_)) {
    io::H5File f(output_, io::H5File::Mode::kRead);
    for (const std::string& g : f.LeafGroups()) done_.insert(DigestOf(g));
  }
  if (!fs::is_directory(parts_dir_)) return;
  std::map<int, std::string> parts;
  for (const auto& e : fs::directory_iterator(parts_dir_)) {
    const std::string file = e.path().filename().string();
    const int n = PartNumber(file);
    if (n >= 0) {
      parts[n] = e.path().string();
    } else if (file.find(".tmp-") != std::string::npos) {
      fs::remove(e.path());  // uncommitted work of a killed run (we hold the lock)
    }
  }
  for (const auto& [n, path] : parts) {
    next_part_ = n + 1;
    try {
      io::H5File f(path, io::H5File::Mode::kRead);
      for (const std::string& g : f.LeafGroups()) done_.insert(DigestOf(g));
      parts_.push_back(path);
      ++resumed_parts_;
    } catch (const std::exception& e) {
      std::cerr << "dedode: " << path << ": dropping an unreadable part (" << e.what() << ")\n";
      fs::remove(path);
      ++dropped_parts_;
    }
  }
}

PartedH5Writer::~PartedH5Writer() {
  if (current_) {
    current_.reset();
    std::error_code ec;
    fs::remove(current_tmp_, ec);  // uncommitted: as if the process had been killed
  }
}

io::H5File& PartedH5Writer::Current() {
  if (!current_) {
    fs::create_directories(parts_dir_);
    char name[32];
    std::snprintf(name, sizeof name, "part-%06d.h5", next_part_++);
    current_final_ = (fs::path(parts_dir_) / name).string();
    current_tmp_ = util::TemporaryPathFor(current_final_);
    current_ = std::make_unique<io::H5File>(current_tmp_, io::H5File::Mode::kCreate);
  }
  return *current_;
}

PartedH5Writer::Digest PartedH5Writer::DigestOf(const std::string& name) {
  Digest d;
  d.a = util::Fnv1a64(name);
  // 8 bytes at a time: multiply, rotate, multiply (MurmurHash's round), then splitmix64's
  // finaliser; the length is mixed in, so that trailing zero bytes count.
  uint64_t h = 0x9e3779b97f4a7c15ull ^ (name.size() * 0xff51afd7ed558ccdull);
  for (size_t i = 0; i < name.size(); i += 8) {
    uint64_t k = 0;
    std::memcpy(&k, name.data() + i, std::min<size_t>(8, name.size() - i));
    k *= 0x87c37b91114253d5ull;
    k = (k << 31) | (k >> 33);
    h = (h ^ (k * 0x4cf5ad432745937full)) * 5 + 0x52dce729;
  }
  h = (h ^ (h >> 30)) * 0xbf58476d1ce4e5b9ull;
  h = (h ^ (h >> 27)) * 0x94d049bb133111ebull;
  d.b = h ^ (h >> 31);
  return d;
}

bool PartedH5Writer::IsDone(const std::string& name) const { return done_.count(DigestOf(name)) > 0; }

void PartedH5Writer::MarkWritten(const std::string& name) {
  done_.insert(DigestOf(name));
  ++pending_;
}

void PartedH5Writer::Commit() {
  if (!current_) return;
  current_->Close();
  current_.reset();
  util::CommitFile(current_tmp_, current_final_);
  io::MarkH5FileProbed(current_final_);  // written here: the final merge reads it without a probe
  parts_.push_back(current_final_);
  pending_ = 0;
}

void PartedH5Writer::Finish() {
  Commit();
  if (parts_.empty()) {
    // Nothing was written (an empty pair list or image folder) and there is no OUTPUT yet:
    // an empty, valid file, so that the next step (hloc, `dedode colmap`) finds one with no
    // groups rather than no file.
    if (!fs::exists(output_)) {
      const std::string tmp = util::TemporaryPathFor(output_);
      io::H5File(tmp, io::H5File::Mode::kCreate).Close();
      util::CommitFile(tmp, output_);
      io::MarkH5FileProbed(output_);
    }
    return;
  }
  if (!fs::exists(output_) && parts_.size() == 1) {
    util::CommitFile(parts_[0], output_);
  } else {
    // The output starts as a copy of OUTPUT (else of the first part), so a resumed run
    // copies its new groups, not the whole file again. Parts never overlap OUTPUT or each
    // other (IsDone() is skipped), except when a part was committed but the process died
    // before it was recorded: the first copy is kept.
    std::vector<std::string> others = parts_;
    std::string base;
    if (fs::exists(output_)) {
      base = output_;
    } else {
      base = others.front();
      others.erase(others.begin());
    }
    AppendToCopyOf(base, others, output_, DuplicateGroups::kKeepFirst);
  }
  parts_.clear();
  fs::remove_all(parts_dir_);
}

namespace {

// Copies the leaf groups of `in` into `out` that are not there yet (`origin`: group -> the
// input it came from, shared by the inputs of one merge). A leaf group below another leaf
// group of the same input came along with it (CopyGroupTo copies everything below); from
// another input it is a duplicate. `already_there`: `in` is the output's byte copy (the
// groups are only recorded).
void AddLeafGroups(const io::H5File& in, io::H5File& out, DuplicateGroups duplicates, bool already_there,
                   std::map<std::string, std::string>& origin, MergeReport& report) {
  const std::string& in_path = in.path();
  uint64_t budget = in.CopyBudget();  // for all of this input's groups together
  for (const std::string& g : in.LeafGroups()) {
    auto it = origin.find(g);
    bool came_along = false;
    for (size_t slash = g.find('/'); it == origin.end() && slash != std::string::npos; slash = g.find('/', slash + 1)) {
      const auto a = origin.find(g.substr(0, slash));
      if (a != origin.end()) {
        it = a;
        came_along = a->second == in_path;
      }
    }
    if (came_along) continue;
    if (it != origin.end()) {
      if (duplicates == DuplicateGroups::kRefuse)
        throw std::runtime_error("merge: '" + g + "' is in both " + it->second + " and " + in_path);
      ++report.duplicates;
      continue;
    }
    if (!already_there) {
      // A group of that name that is no earlier input's leaf group: a parent of one, or (in a
      // copy of a base) a group holding no datasets. Refused in either mode: keeping either
      // side would drop the other's datasets.
      if (out.Exists(g))
        throw std::runtime_error("merge: '" + g + "' of " + in_path +
                                 " is already a group of the output (from an earlier input) that holds no datasets "
                                 "of its own; cannot join the two");
      in.CopyGroupTo(g, out, &budget);
    }
    origin[g] = in_path;
    ++report.groups;
  }
}

// `to` becomes a byte copy of `from`: a reflink (FICLONE) where the file system shares
// blocks (btrfs, XFS), else an in-kernel copy (std::filesystem::copy_file).
void CopyFileBytes(const std::string& from, const std::string& to) {
#ifdef __linux__
  const int in = ::open(from.c_str(), O_RDONLY | O_CLOEXEC);
  if (in >= 0) {
    const int out = ::open(to.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    const bool cloned = out >= 0 && ::ioctl(out, FICLONE, in) == 0;
    if (out >= 0) ::close(out);
    ::close(in);
    if (cloned) {
      fs::permissions(to, fs::status(from).permissions());  // as copy_file does
      return;
    }
  }
#endif
  std::error_code ec;
  fs::copy_file(from, to, fs::copy_options::overwrite_existing, ec);
  if (ec) {
    const bool full = ec.value() == ENOSPC || ec.value() == EDQUOT;  // WriteErrorText's hint
    throw std::runtime_error("merge: cannot copy " + from + " to " + to + ": " +
                             (full ? util::WriteErrorText(ec.value()) : ec.message()));
  }
}

}  // namespace

MergeReport MergeH5Files(const std::vector<std::string>& inputs, const std::string& output,
                         DuplicateGroups duplicates) {
  if (inputs.empty()) throw std::invalid_argument("merge: no input files");
  const std::string tmp = util::TemporaryPathFor(output);
  MergeReport report;
  try {
    io::H5File out(tmp, io::H5File::Mode::kCreate);
    std::map<std::string, std::string> origin;
    for (const std::string& in_path : inputs)
      AddLeafGroups(io::H5File(in_path, io::H5File::Mode::kRead), out, duplicates, false, origin, report);
    out.Close();
  } catch (...) {
    std::error_code ec;
    fs::remove(tmp, ec);
    throw;
  }
  util::CommitFile(tmp, output);
  io::MarkH5FileProbed(output);
  return report;
}

namespace {

// What the append child sends back: the report, or an error message.
struct AppendReply {
  int64_t groups = 0, duplicates = 0;
  int32_t error_bytes = 0;  // > 0: a message of this many bytes follows
};

// The append itself (in the child): copy, open read-write, add the others' groups, close.
MergeReport AppendInto(const io::H5File& base, const std::vector<std::string>& others, const std::string& tmp,
                       DuplicateGroups duplicates) {
  CopyFileBytes(base.path(), tmp);
  // The copy keeps `base`'s mode (copy_file) plus the owner's read and write bits, which the
  // append needs.
  fs::permissions(tmp, fs::perms::owner_read | fs::perms::owner_write, fs::perm_options::add);
  io::MarkH5FileProbed(tmp);  // the bytes of `base`, which the caller's open probed
  io::H5File out(tmp, io::H5File::Mode::kReadWrite);
  std::map<std::string, std::string> origin;
  MergeReport report;
  AddLeafGroups(base, out, duplicates, true, origin, report);
  for (const std::string& in_path : others)
    AddLeafGroups(io::H5File(in_path, io::H5File::Mode::kRead), out, duplicates, false, origin, report);
  out.Close();
  return report;
}

bool WriteAll(int fd, const void* data, size_t n) {
  const char* p = static_cast<const char*>(data);
  while (n > 0) {
    const ssize_t w = ::write(fd, p, n);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return false;
    p += w;
    n -= size_t(w);
  }
  return true;
}

}  // namespace

MergeReport AppendToCopyOf(const std::string& base, const std::vector<std::string>& others, const std::string& output,
                           DuplicateGroups duplicates) {
  // Opened here first: a missing, non-HDF5 or crashing `base` is refused naming it (the
  // probe), before anything is copied.
  const io::H5File base_file(base, io::H5File::Mode::kRead);
  const std::string tmp = util::TemporaryPathFor(output);
  // The append writes into structures of the copy that reading never decodes (free-space
  // lists, group heaps and B-trees of `base`), which the read-only probe (io/h5_probe.h)
  // cannot vouch for: it runs in a forked child, so that a libhdf5 crash there becomes a
  // rebuild (MergeH5Files, which only writes a new file), said on stderr, not the end of
  // this process.
  int fds[2];
  if (::pipe(fds) != 0) throw std::runtime_error("merge: cannot create a pipe: " + std::string(std::strerror(errno)));
  std::cout.flush();
  std::cerr.flush();
  const pid_t pid = ::fork();
  if (pid < 0) {
    ::close(fds[0]);
    ::close(fds[1]);
    throw std::runtime_error("merge: cannot fork: " + std::string(std::strerror(errno)));
  }
  if (pid == 0) {
    ::close(fds[0]);
    util::ResetCrashSignalsInChild();                             // a crash here ends the child by its signal
    if (std::getenv("DEDODE_TEST_APPEND_CRASH")) raise(SIGSEGV);  // the test of the fallback below
    AppendReply reply;
    std::string message;
    try {
      const MergeReport r = AppendInto(base_file, others, tmp, duplicates);
      reply.groups = r.groups;
      reply.duplicates = r.duplicates;
    } catch (const std::exception& e) {
      message = e.what();
      if (message.empty()) message = "unknown error";
      reply.error_bytes = int32_t(std::min<size_t>(message.size(), 1 << 20));
    }
    const bool sent = WriteAll(fds[1], &reply, sizeof reply) && WriteAll(fds[1], message.data(), reply.error_bytes);
    _exit(sent ? 0 : 2);  // no atexit handlers, no flushes of the parent's buffers
  }
  ::close(fds[1]);
  std::string bytes;
  char buf[4096];
  for (;;) {
    const ssize_t n = ::read(fds[0], buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    bytes.append(buf, size_t(n));
  }
  ::close(fds[0]);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {}
  AppendReply reply;
  const bool complete = WIFEXITED(status) && WEXITSTATUS(status) == 0 && bytes.size() >= sizeof reply;
  if (complete) std::memcpy(&reply, bytes.data(), sizeof reply);
  if (!complete || bytes.size() != sizeof reply + size_t(reply.error_bytes)) {
    std::error_code ec;
    fs::remove(tmp, ec);
    std::cerr << "dedode: " << base << ": adding groups to a copy of it failed ("
              << (WIFSIGNALED(status) ? "libhdf5 crashed: signal " + std::to_string(WTERMSIG(status))
                                      : "exit code " + std::to_string(WIFEXITED(status) ? WEXITSTATUS(status) : -1))
              << "); copying every group into a new file instead\n";
    std::vector<std::string> inputs{base};
    inputs.insert(inputs.end(), others.begin(), others.end());
    return MergeH5Files(inputs, output, duplicates);
  }
  if (reply.error_bytes > 0) {
    std::error_code ec;
    fs::remove(tmp, ec);
    throw std::runtime_error(bytes.substr(sizeof reply));
  }
  util::CommitFile(tmp, output);
  io::MarkH5FileProbed(output);
  MergeReport report;
  report.groups = reply.groups;
  report.duplicates = reply.duplicates;
  return report;
}

}  // namespace dedode::interop
