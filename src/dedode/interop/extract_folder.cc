#include "dedode/interop/extract_folder.h"

#include <condition_variable>
#include <deque>
#include <filesystem>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <thread>
#include <unordered_set>

#include "dedode/interop/h5_parts.h"
#include "dedode/io/image.h"
#include "dedode/io/image_list.h"
#include "dedode/util/fnv1a.h"
#include "dedode/util/interrupt.h"
#include "dedode/util/process_stats.h"

namespace dedode::interop {
namespace fs = std::filesystem;

void FolderExtractionOptions::Check() const {
  if (images_dir.empty()) throw std::invalid_argument("extract: the image folder is not set");
  if (output.empty()) throw std::invalid_argument("extract: the output file (-o) is not set");
  if (shard_count < 1 || shard_index < 1 || shard_index > shard_count)
    throw std::invalid_argument("extract: --shard must be k/n with 1 <= k <= n, got " + std::to_string(shard_index) +
                                "/" + std::to_string(shard_count));
  if (commit_every < 1) throw std::invalid_argument("extract: --commit-every must be >= 1");
  if (!(commit_seconds > 0)) throw std::invalid_argument("extract: --commit-seconds must be > 0");
  if (prefetch < 1 || prefetch > 64) throw std::invalid_argument("extract: --prefetch must be in [1, 64]");
  h5.Check();
}

int ShardOf(const std::string& name, int count) {
  return 1 + static_cast<int>(util::Fnv1a64(name) % static_cast<uint64_t>(count));
}

namespace {

struct Decoded {
  std::string name;
  std::optional<io::PreparedImage> image;
  std::string error;
};

// Decodes images on its own thread into a bounded queue.
class Prefetcher {
 public:
  Prefetcher(std::vector<std::string> names, std::string root, io::ImageSizeOptions size, int depth)
      : names_(std::move(names)), root_(std::move(root)), size_(size), depth_(depth) {
    thread_ = std::thread([this] { Run(); });
  }
  ~Prefetcher() {
    {
      std::lock_guard<std::mutex> l(m_);
      stop_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }
  // The next image in order; false when all were handed out.
  bool Next(Decoded* out) {
    std::unique_lock<std::mutex> l(m_);
    cv_.wait(l, [&] { return !queue_.empty() || finished_; });
    if (queue_.empty()) return false;
    *out = std::move(queue_.front());
    queue_.pop_front();
    cv_.notify_all();
    return true;
  }

 private:
  void Run() {
    for (const std::string& name : names_) {
      Decoded d;
      d.name = name;
      try {
        d.image = io::PrepareImage((fs::path(root_) / name).string(), size_);
      } catch (const std::exception& e) {
        d.error = e.what();
      }
      std::unique_lock<std::mutex> l(m_);
      cv_.wait(l, [&] { return static_cast<int>(queue_.size()) < depth_ || stop_; });
      if (stop_) return;
      queue_.push_back(std::move(d));
      cv_.notify_all();
    }
    std::lock_guard<std::mutex> l(m_);
    finished_ = true;
    cv_.notify_all();
  }

  std::vector<std::string> names_;
  std::string root_;
  io::ImageSizeOptions size_;
  int depth_;
  std::mutex m_;
  std::condition_variable cv_;
  std::deque<Decoded> queue_;
  bool finished_ = false, stop_ = false;
  std::thread thread_;
};

}  // namespace

FolderExtractionReport ExtractFolder(feature::Extractor& extractor, const FolderExtractionOptions& o,
                                     const std::function<void(const FolderExtractionProgress&)>& progress) {
  o.Check();
  if (!extractor.has_descriptor()) throw std::invalid_argument("extract: the extractor needs a descriptor");
  const auto t0 = util::Clock::now();
  FolderExtractionReport report;
  std::vector<std::string> names = o.names;
  if (names.empty()) {
    const fs::path root = fs::path(o.images_dir);
    for (const std::string& p : io::ListImages(o.images_dir))
      names.push_back(fs::path(p).lexically_relative(root).generic_string());
  } else if (!fs::is_directory(o.images_dir)) {
    throw std::runtime_error("extract: '" + o.images_dir + "' is not a folder");
  }
  if (names.empty()) throw std::runtime_error("extract: no images in '" + o.images_dir + "' (nor in its subfolders)");
  {
    // A name listed twice is extracted once (a second copy would be refused by the part
    // file it shares with the first, or counted twice).
    std::unordered_set<std::string> seen;
    size_t kept = 0;
    for (size_t i = 0; i < names.size(); ++i)
      if (seen.insert(names[i]).second) {
        if (kept != i) names[kept] = std::move(names[i]);  // (a self-move would empty the name)
        ++kept;
      }
    report.repeated = static_cast<int64_t>(names.size() - kept);
    names.resize(kept);
  }
  report.listed = static_cast<int64_t>(names.size());
  for (const std::string& n : names) io::CheckH5Name(n, "extract: image name");

  PartedH5Writer writer(o.output);
  report.resumed_parts = writer.resumed_parts();
  std::vector<std::string> todo;
  for (const std::string& n : names) {
    if (ShardOf(n, o.shard_count) != o.shard_index) continue;
    ++report.in_shard;
    if (writer.IsDone(n))
      ++report.skipped;
    else
      todo.push_back(n);
  }
  FolderExtractionProgress p;
  p.total = static_cast<int64_t>(todo.size());
  Prefetcher prefetcher(todo, o.images_dir, extractor.options().size, o.prefetch);
  auto part_opened = util::Clock::now();
  Decoded d;
  while (prefetcher.Next(&d)) {
    if (!d.image) {
      report.failures.push_back(d.name + ": " + d.error);
      p.keypoints = 0;
    } else {
      const feature::ImageFeatures f = extractor.Extract(*d.image);
      const int iw = static_cast<int>(d.image->tensor.size(3)), ih = static_cast<int>(d.image->tensor.size(2));
      if (writer.pending() == 0) part_opened = util::Clock::now();
      WriteFeatures(writer.Current(), d.name, f, iw, ih, o.h5);
      writer.MarkWritten(d.name);
      ++report.extracted;
      p.keypoints = f.keypoints.size(0);
      report.keypoints += p.keypoints;
      if (writer.pending() >= o.commit_every || util::SecondsSince(part_opened) >= o.commit_seconds) writer.Commit();
    }
    ++p.done;
    p.name = d.name;
    p.elapsed_s = util::SecondsSince(t0);
    if (progress) progress(p);
    if (util::StopRequested()) {
      report.stopped = true;
      break;
    }
  }
  writer.End(report.stopped);
  report.seconds = util::SecondsSince(t0);
  return report;
}

}  // namespace dedode::interop
