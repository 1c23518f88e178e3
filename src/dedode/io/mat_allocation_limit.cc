#include "dedode/io/mat_allocation_limit.h"

#include <opencv2/core/mat.hpp>

#include <algorithm>
#include <mutex>
#include <string>

namespace dedode::io {
namespace {

thread_local size_t tl_limit = 0;
thread_local double tl_refused = 0;  // largest refused request of the innermost scope

class LimitingAllocator : public cv::MatAllocator {
 public:
  explicit LimitingAllocator(cv::MatAllocator* base) : base_(base) {}

  cv::UMatData* allocate(int dims, const int* sizes, int type, void* data, size_t* step, cv::AccessFlag flags,
                         cv::UMatUsageFlags usage) const override {
    if (tl_limit != 0 && data == nullptr) {
      // In double: the product of the sides can overflow size_t.
      double bytes = double(CV_ELEM_SIZE(type));
      for (int i = 0; i < dims; ++i) bytes *= double(sizes[i]);
      if (bytes > double(tl_limit)) {
        tl_refused = std::max(tl_refused, bytes);
        CV_Error(cv::Error::StsNoMem, "dedode: refused a " + std::to_string(int64_t(std::min(bytes, 1e18))) +
                                          "-byte image buffer, above the limit of " + std::to_string(tl_limit) +
                                          " bytes for this file");
      }
    }
    return base_->allocate(dims, sizes, type, data, step, flags, usage);
  }
  bool allocate(cv::UMatData* u, cv::AccessFlag flags, cv::UMatUsageFlags usage) const override {
    return base_->allocate(u, flags, usage);
  }
  void deallocate(cv::UMatData* u) const override { base_->deallocate(u); }

 private:
  cv::MatAllocator* base_;
};

// Installs a forwarder to the current default allocator unless ours is the default.
// Called while the library loads, before any thread of ours can create a Mat, and again by
// each scope in case someone replaced the default since (cv::Mat::setDefaultAllocator).
// Forwarders are never freed: OpenCV keeps pointing at them until the process ends. The
// buffers they hand out belong to the base allocator (UMatData::currAllocator), which
// frees them.
void EnsureInstalled() {
  static std::mutex mutex;
  static const cv::MatAllocator* ours = nullptr;
  std::lock_guard<std::mutex> lock(mutex);
  cv::MatAllocator* current = cv::Mat::getDefaultAllocator();
  if (current == ours) return;
  auto* forwarder = new LimitingAllocator(current);
  cv::Mat::setDefaultAllocator(forwarder);
  ours = forwarder;
}

[[maybe_unused]] const bool installed = (EnsureInstalled(), true);

}  // namespace

ScopedMatAllocationLimit::ScopedMatAllocationLimit(size_t max_bytes)
    : previous_(tl_limit), previous_refused_(tl_refused) {
  EnsureInstalled();
  max_bytes = std::max<size_t>(max_bytes, 1);
  tl_limit = previous_ == 0 ? max_bytes : std::min(previous_, max_bytes);
  tl_refused = 0;
}

ScopedMatAllocationLimit::~ScopedMatAllocationLimit() {
  tl_limit = previous_;
  tl_refused = std::max(previous_refused_, tl_refused);
}

double ScopedMatAllocationLimit::refused_bytes() const { return tl_refused; }

size_t MatAllocationLimit() { return tl_limit; }

}  // namespace dedode::io
