#include "dedode/io/mat_allocation_limit.h"

#include <opencv2/core/mat.hpp>

#include <algorithm>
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
        CV_Error(cv::Error::StsNoMem, "dedode: refused a " + std::to_string(int64_t(bytes)) +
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

// Installed while the library loads, before any thread of ours can create a Mat. The
// buffers it hands out belong to the base allocator (UMatData::currAllocator), which frees
// them, so it never has to outlive them.
struct Installer {
  Installer() {
    static LimitingAllocator a(cv::Mat::getDefaultAllocator());
    cv::Mat::setDefaultAllocator(&a);
  }
};
const Installer installer;

}  // namespace

ScopedMatAllocationLimit::ScopedMatAllocationLimit(size_t max_bytes)
    : previous_(tl_limit), previous_refused_(tl_refused) {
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
