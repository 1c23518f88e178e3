#include "dedode/interop/h5_parts.h"

#include <cstdio>
#include <iostream>
#include <filesystem>
#include <map>
#include <stdexcept>

#include "dedode/io/h5_probe.h"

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
    for (const std::string& g : f.LeafGroups()) done_.insert(g);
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
      for (const std::string& g : f.LeafGroups()) done_.insert(g);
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

void PartedH5Writer::MarkWritten(const std::string& name) {
  done_.insert(name);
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
    std::vector<std::string> inputs;
    if (fs::exists(output_)) inputs.push_back(output_);
    inputs.insert(inputs.end(), parts_.begin(), parts_.end());
    // Parts never overlap OUTPUT or each other (done() is skipped), except when a part was
    // committed but the process died before it was recorded: keep the first copy.
    MergeH5Files(inputs, output_, DuplicateGroups::kKeepFirst);
  }
  parts_.clear();
  fs::remove_all(parts_dir_);
}

MergeReport MergeH5Files(const std::vector<std::string>& inputs, const std::string& output,
                         DuplicateGroups duplicates) {
  if (inputs.empty()) throw std::invalid_argument("merge: no input files");
  const std::string tmp = util::TemporaryPathFor(output);
  MergeReport report;
  try {
    io::H5File out(tmp, io::H5File::Mode::kCreate);
    std::map<std::string, std::string> origin;  // group -> input it came from
    for (const std::string& in_path : inputs) {
      io::H5File in(in_path, io::H5File::Mode::kRead);
      uint64_t budget = in.CopyBudget();  // for all of this input's groups together
      for (const std::string& g : in.LeafGroups()) {
        // A leaf group below another leaf group came along with it (CopyGroupTo copies
        // everything below); from another input it is a duplicate.
        auto it = origin.find(g);
        bool came_along = false;
        for (size_t slash = g.find('/'); it == origin.end() && slash != std::string::npos;
             slash = g.find('/', slash + 1)) {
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
        in.CopyGroupTo(g, out, &budget);
        origin[g] = in_path;
        ++report.groups;
      }
    }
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
