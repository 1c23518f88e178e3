#include "dedode/util/allocator.h"

#include <c10/core/CPUAllocator.h>
#include <sys/mman.h>
#include <sys/resource.h>

#include <algorithm>
#include <cstdlib>
#include <iterator>
#include <map>
#include <mutex>
#include <new>
#include <stdexcept>
#include <unordered_map>
#include <fstream>
#include <sstream>
#include <string>

namespace dedode::util {

void CachingAllocatorOptions::Check() const {
  if (!(max_slack >= 0)) throw std::invalid_argument("CachingAllocatorOptions::max_slack must be >= 0");
  if (min_block_bytes == 0) throw std::invalid_argument("CachingAllocatorOptions::min_block_bytes must be > 0");
  if (slab_bytes > (size_t(1) << 40))
    throw std::invalid_argument("CachingAllocatorOptions::slab_bytes must be at most 1 TiB, got " +
                                std::to_string(slab_bytes));
}
namespace {


#if defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(memory_sanitizer)
#define DEDODE_SANITIZED_HEAP 1
#endif
#endif
#if defined(__linux__) && !defined(__SANITIZE_ADDRESS__) && !defined(DEDODE_SANITIZED_HEAP)
#define DEDODE_CACHING_ALLOCATOR 1
#endif

#ifdef DEDODE_CACHING_ALLOCATOR
class CachingCpuAllocator;
CachingCpuAllocator* g_allocator = nullptr;

// Data pointer == context (oneDNN's ideep allocates through raw_allocate, which needs
// that), so blocks are found by address.
class CachingCpuAllocator final : public c10::Allocator {
 public:
  explicit CachingCpuAllocator(c10::Allocator* fallback) : fallback_(fallback) {}

  void SetOptions(const CachingAllocatorOptions& o) {
    std::lock_guard<std::mutex> lock(mutex_);
    options_ = o;
    TrimLocked(options_.max_cached_bytes);
  }

  c10::DataPtr allocate(size_t n) const override {
    auto* self = const_cast<CachingCpuAllocator*>(this);  // c10::Allocator::allocate is const
    if (n < self->MinBlock()) {
      c10::DataPtr small = fallback_->allocate(n);
      void* p = small.release_context();  // the default allocator: context == data
      return c10::DataPtr(p, p, &CachingCpuAllocator::Free, c10::Device(c10::DeviceType::CPU));
    }
    void* p = self->AllocateBlock(n);
    return c10::DataPtr(p, p, &CachingCpuAllocator::Free, c10::Device(c10::DeviceType::CPU));
  }
  c10::DeleterFnPtr raw_deleter() const override { return &CachingCpuAllocator::Free; }

  void Release() {
    std::lock_guard<std::mutex> lock(mutex_);
    TrimLocked(0);
  }

  CachingAllocatorStats Stats() {
    std::lock_guard<std::mutex> lock(mutex_);
    return stats_;
  }

  void ResetPeak() {
    std::lock_guard<std::mutex> lock(mutex_);
    stats_.peak_live_bytes = stats_.live_bytes;
  }

 private:
  static size_t RoundUp(size_t n) {
    const size_t unit = n >= (size_t(4) << 20)    ? (size_t(2) << 20)
                        : n >= (size_t(64) << 10) ? (size_t(64) << 10)
                                                  : (size_t(4) << 10);  // pages: TrimLocked unmaps whole ones
    return (n + unit - 1) / unit * unit;
  }

  size_t MinBlock() {
    std::lock_guard<std::mutex> lock(mutex_);
    return options_.min_block_bytes;
  }

  void* AllocateBlock(size_t n) {
    const size_t want = RoundUp(n);
    size_t map = want;  // bytes to map on a miss
    {
      std::lock_guard<std::mutex> lock(mutex_);
      // Best fit: the smallest free block that holds the request. Taken whole when it is at
      // most (1 + max_slack) x the request, else split: the request gets its start, the
      // rest stays free. Splitting (with the merging in Free) lets the first image reuse the
      // memory its earlier stages freed instead of mapping, faulting in and zeroing fresh
      // pages: the first 784x784 detect + describe mapped 1.8x its peak live bytes before.
      auto it = free_.lower_bound(want);
      if (it != free_.end()) {
        size_t size = it->first;
        char* p = it->second;
        EraseFreeLocked(it);
        if (double(size) > double(want) * (1.0 + options_.max_slack)) {
          InsertFreeLocked(p + want, size - want);
          size = want;
        }
        stats_.live_bytes += size;
        stats_.peak_live_bytes = std::max(stats_.peak_live_bytes, stats_.live_bytes);
        ++stats_.hits;
        live_.emplace(p, size);
        return p;
      }
      ++stats_.misses;
      // Small requests get a slab: one huge-page mapping that later small ones are carved
      // from (per-tensor mappings under 2 MiB could only be faulted in 4 KiB pages).
      // Only where the cache may keep the rest (max_cached_bytes 0 = cache nothing).
      const size_t slab = RoundUp(options_.slab_bytes);
      if (options_.slab_bytes > 0 && want < options_.slab_bytes / 8 && options_.max_cached_bytes >= slab - want)
        map = slab;
      // Keep cached + new within the bound before mapping more.
      TrimLocked(options_.max_cached_bytes > map ? options_.max_cached_bytes - map : 0);
    }
    void* p = mmap(nullptr, map, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED && map > want) {  // no room for a slab: the request alone
      map = want;
      p = mmap(nullptr, map, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    }
    if (p == MAP_FAILED) {
      Release();  // give the cache back and try once more
      p = mmap(nullptr, map, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
      if (p == MAP_FAILED) throw std::bad_alloc();
    }
#ifdef MADV_HUGEPAGE
    if (options_.huge_pages) madvise(p, map, MADV_HUGEPAGE);
#endif
    std::lock_guard<std::mutex> lock(mutex_);
    stats_.live_bytes += want;
    stats_.peak_live_bytes = std::max(stats_.peak_live_bytes, stats_.live_bytes);
    ++stats_.mapped_blocks;
    stats_.mapped_bytes += map;
    live_.emplace(static_cast<char*>(p), want);
    if (map > want) InsertFreeLocked(static_cast<char*>(p) + want, map - want);  // the slab's rest
    return p;
  }

  static void Free(void* p) {
    if (!p) return;
    CachingCpuAllocator* self = g_allocator;
    {
      std::lock_guard<std::mutex> lock(self->mutex_);
      auto it = self->live_.find(static_cast<char*>(p));
      if (it != self->live_.end()) {
        const size_t size = it->second;
        self->live_.erase(it);
        self->stats_.live_bytes -= size;
        self->InsertFreeLocked(static_cast<char*>(p), size);
        self->TrimLocked(self->options_.max_cached_bytes);
        return;
      }
    }
    self->fallback_->raw_deleter()(p);  // a small block of the default allocator
  }

  // Adds [p, p + size) to the free blocks, merged with free neighbours that touch it (parts
  // of one split block, or adjacent mappings: munmap takes any page-aligned range).
  void InsertFreeLocked(char* p, size_t size) {
    auto next = free_by_addr_.lower_bound(p);
    if (next != free_by_addr_.end() && p + size == next->first) {
      size += next->second;
      EraseFreeLocked(next->first, next->second);
      next = free_by_addr_.lower_bound(p);
    }
    if (next != free_by_addr_.begin()) {
      auto prev = std::prev(next);
      if (prev->first + prev->second == p) {
        p = prev->first;
        size += prev->second;
        EraseFreeLocked(prev->first, prev->second);
      }
    }
    free_.emplace(size, p);
    free_by_addr_.emplace(p, size);
    stats_.cached_bytes += size;
  }

  void EraseFreeLocked(std::multimap<size_t, char*>::iterator it) {
    stats_.cached_bytes -= it->first;
    free_by_addr_.erase(it->second);
    free_.erase(it);
  }
  void EraseFreeLocked(char* p, size_t size) {
    auto [lo, hi] = free_.equal_range(size);
    for (auto it = lo; it != hi; ++it)
      if (it->second == p) return EraseFreeLocked(it);
    throw std::logic_error("caching allocator: free block index out of sync");
  }

  // Unmaps free memory, largest blocks first, until at most `limit` bytes stay cached. A
  // block larger than the excess loses only its tail: merged blocks can hold most of the
  // cache, and unmapping one whole would make the next image fault it all in again.
  void TrimLocked(size_t limit) {
    constexpr size_t kUnit = size_t(4) << 10;  // every block start, size and split is a multiple of it (a page)
    while (stats_.cached_bytes > limit && !free_.empty()) {
      auto it = std::prev(free_.end());
      char* p = it->second;
      const size_t size = it->first;
      const size_t cut = std::min(size, (stats_.cached_bytes - limit + kUnit - 1) / kUnit * kUnit);
      EraseFreeLocked(it);
      munmap(p + (size - cut), cut);
      if (cut < size) InsertFreeLocked(p, size - cut);
    }
  }

  c10::Allocator* fallback_;
  CachingAllocatorOptions options_;
  std::mutex mutex_;
  std::multimap<size_t, char*> free_;     // free blocks by size
  std::map<char*, size_t> free_by_addr_;  // the same blocks by address (merging)
  std::unordered_map<char*, size_t> live_;
  CachingAllocatorStats stats_;
};

std::mutex g_install_mutex;
#endif

}  // namespace

bool InstallCachingAllocator(const CachingAllocatorOptions& options) {
  if (const char* e = std::getenv("DEDODE_DEFAULT_MALLOC"); e && *e == '1') return false;  // opt out
#ifdef DEDODE_CACHING_ALLOCATOR
  options.Check();
  std::lock_guard<std::mutex> lock(g_install_mutex);
  if (!g_allocator) {
    g_allocator = new CachingCpuAllocator(c10::GetCPUAllocator());  // lives to the end of the process
    c10::SetCPUAllocator(g_allocator, /*priority=*/1);
  }
  g_allocator->SetOptions(options);
  return true;
#else
  (void)options;
  return false;
#endif
}

bool EnsureCachingAllocator() {
  if (const char* e = std::getenv("DEDODE_DEFAULT_MALLOC"); e && *e == '1') return false;
#ifdef DEDODE_CACHING_ALLOCATOR
  {
    std::lock_guard<std::mutex> lock(g_install_mutex);
    if (g_allocator) return true;  // keeps the options of an earlier install
  }
  return InstallCachingAllocator();
#else
  return false;
#endif
}

bool CachingAllocatorInstalled() {
#ifdef DEDODE_CACHING_ALLOCATOR
  std::lock_guard<std::mutex> lock(g_install_mutex);
  return g_allocator != nullptr;
#else
  return false;
#endif
}

void ReleaseCachedMemory() {
#ifdef DEDODE_CACHING_ALLOCATOR
  if (g_allocator) g_allocator->Release();
#endif
}

void ResetPeakLiveBytes() {
#ifdef DEDODE_CACHING_ALLOCATOR
  if (g_allocator) g_allocator->ResetPeak();
#endif
}

CachingAllocatorStats GetCachingAllocatorStats() {
#ifdef DEDODE_CACHING_ALLOCATOR
  if (g_allocator) return g_allocator->Stats();
#endif
  return {};
}

}  // namespace dedode::util
