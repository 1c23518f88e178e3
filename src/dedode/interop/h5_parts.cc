#include "dedode/interop/h5_parts.h"

#include <cerrno>
#include <cstdio>
#include <functional>
#include <filesystem>
#include <iostream>
#include <map>
#include <stdexcept>

#ifdef __linux__
#include <fcntl.h>
#include <linux/fs.h>
#include <sys/ioctl.h>
#include <unistd.h>
#endif

#include "dedode/io/h5_probe.h"
#include "dedode/util/atomic_file.h"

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
  d.a = 0xcbf29ce484222325ull;  // FNV-1a, 64 bits
  for (const unsigned char c : name) d.a = (d.a ^ c) * 0x100000001b3ull;
  d.b = std::hash<std::string>{}(name);  // libstdc++: MurmurHash2, 64 bits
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
  if (parts_.empty()) return;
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
    if (!already_there) in.CopyGroupTo(g, out, &budget);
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

MergeReport AppendToCopyOf(const std::string& base, const std::vector<std::string>& others, const std::string& output,
                           DuplicateGroups duplicates) {
  const std::string tmp = util::TemporaryPathFor(output);
  MergeReport report;
  try {
    io::ProbeH5File(base);  // a no-op for an OUTPUT the writer has read (probed once per process)
    CopyFileBytes(base, tmp);
    io::MarkH5FileProbed(tmp);  // the same bytes
    // The copy keeps `base`'s mode (copy_file) plus the owner's write bit, which the
    // append needs.
    fs::permissions(tmp, fs::perms::owner_read | fs::perms::owner_write, fs::perm_options::add);
    io::H5File out(tmp, io::H5File::Mode::kReadWrite);
    std::map<std::string, std::string> origin;
    AddLeafGroups(io::H5File(base, io::H5File::Mode::kRead), out, duplicates, true, origin, report);
    for (const std::string& in_path : others)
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

}  // namespace dedode::interop
