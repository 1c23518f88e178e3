#include "dedode/util/allocator.h"
#include "dedode/util/process_stats.h"

#include <ATen/ATen.h>
#include <c10/core/CPUAllocator.h>
#include <gtest/gtest.h>

namespace dedode::util {
namespace {

TEST(CachingAllocator, ReusesFreedBlocksAndBoundsTheCache) {
  CachingAllocatorOptions o;
  o.max_cached_bytes = size_t(64) << 20;
  if (!InstallCachingAllocator(o)) GTEST_SKIP() << "caching allocator not installed here (sanitizer or opt-out)";
  ReleaseCachedMemory();
  const CachingAllocatorStats s0 = GetCachingAllocatorStats();
  ResetPeakLiveBytes();
  void* first = nullptr;
  {
    at::Tensor t = at::full({int64_t(4) << 20}, 3.0f);  // 16 MiB
    first = t.data_ptr();
    EXPECT_EQ(t.sum().item<double>(), 3.0 * (4 << 20));
    EXPECT_GE(GetCachingAllocatorStats().live_bytes, s0.live_bytes + (size_t(16) << 20));
  }
  EXPECT_GE(GetCachingAllocatorStats().cached_bytes, size_t(16) << 20);
  EXPECT_GE(GetCachingAllocatorStats().peak_live_bytes, s0.live_bytes + (size_t(16) << 20));
  ResetPeakLiveBytes();
  EXPECT_EQ(GetCachingAllocatorStats().peak_live_bytes, GetCachingAllocatorStats().live_bytes);
  {
    // A slightly smaller request is served from the freed block; its old values are there
    // (no zeroing) and the new tensor works.
    at::Tensor t = at::empty({(int64_t(4) << 20) - 1000});
    EXPECT_EQ(t.data_ptr(), first);
    t.fill_(1.0f);
    EXPECT_EQ(t.sum().item<double>(), double((4 << 20) - 1000));
  }
  const CachingAllocatorStats s1 = GetCachingAllocatorStats();
  EXPECT_GE(s1.hits, s0.hits + 1);
  {
    // Much smaller (beyond the 25% slack): carved from the start of the 16 MiB block, the
    // rest stays free and serves a second request without mapping anything.
    const size_t mapped = GetCachingAllocatorStats().mapped_blocks;
    at::Tensor t = at::ones({int64_t(1) << 20});  // 4 MiB
    EXPECT_EQ(t.data_ptr(), first);
    at::Tensor u = at::full({int64_t(2) << 20}, 2.0f);  // 8 MiB from the remaining 12
    EXPECT_EQ(static_cast<char*>(u.data_ptr()), static_cast<char*>(first) + (size_t(4) << 20));
    EXPECT_EQ(t.sum().item<double>(), double(1 << 20));  // the two do not overlap
    EXPECT_EQ(u.sum().item<double>(), 2.0 * (2 << 20));
    EXPECT_EQ(GetCachingAllocatorStats().mapped_blocks, mapped);
  }
  {
    // Freed, the pieces merge again: the whole 16 MiB comes back as one block.
    const size_t mapped = GetCachingAllocatorStats().mapped_blocks;
    at::Tensor t = at::empty({int64_t(4) << 20});
    EXPECT_EQ(t.data_ptr(), first);
    EXPECT_EQ(GetCachingAllocatorStats().mapped_blocks, mapped);
  }
  // Freeing more than the bound keeps at most max_cached_bytes.
  {
    std::vector<at::Tensor> many;
    for (int i = 0; i < 8; ++i) many.push_back(at::ones({int64_t(4) << 20}));
  }
  EXPECT_LE(GetCachingAllocatorStats().cached_bytes, o.max_cached_bytes);
  // ... and only the excess goes: the freed blocks merge into one, which must not be unmapped whole.
  EXPECT_GE(GetCachingAllocatorStats().cached_bytes, o.max_cached_bytes - (size_t(64) << 10));
  // Small tensors and oneDNN-style raw allocations go through the same allocator.
  c10::Allocator* a = c10::GetCPUAllocator();
  for (size_t n : {size_t(100), size_t(8) << 20}) {
    void* p = a->raw_allocate(n);
    ASSERT_NE(p, nullptr);
    static_cast<char*>(p)[n - 1] = 7;
    a->raw_deallocate(p);
  }
  ReleaseCachedMemory();
  EXPECT_EQ(GetCachingAllocatorStats().cached_bytes, 0u);
  EXPECT_THROW(InstallCachingAllocator({size_t(1) << 20, -1.0}), std::invalid_argument);
  InstallCachingAllocator();  // back to the defaults
}

// Small blocks (from 1 KiB) are whole 4 KiB pages, so unmapping free ones never takes a
// live neighbour's page: free one of two adjacent small tensors, release the cache, and the
// other is still there and writable.
TEST(CachingAllocator, SmallBlocksArePagesAndReleaseKeepsLiveNeighbours) {
  CachingAllocatorOptions o;
  if (!InstallCachingAllocator(o)) GTEST_SKIP() << "caching allocator not installed here (sanitizer or opt-out)";
  ReleaseCachedMemory();
  at::Tensor a = at::full({375}, 1.0f);  // 1500 bytes
  at::Tensor b = at::full({375}, 2.0f);
  at::Tensor c = at::full({1100}, 3.0f);  // 4400 bytes: two pages
  for (const at::Tensor* t : {&a, &b, &c}) EXPECT_EQ(reinterpret_cast<uintptr_t>(t->data_ptr()) % 4096, 0u);
  EXPECT_EQ(static_cast<char*>(b.data_ptr()) - static_cast<char*>(a.data_ptr()), 4096);
  a = at::Tensor();
  ReleaseCachedMemory();
  b.fill_(5.0f);  // a SIGSEGV here if a's unmapping had taken b's page
  c.fill_(6.0f);
  EXPECT_EQ(b.sum().item<double>(), 375 * 5.0);
  EXPECT_EQ(c.sum().item<double>(), 1100 * 6.0);
}

// Requests under slab_bytes / 8 that no free block holds map one slab (huge pages) and
// later small ones are carved from it, next to each other, without mapping again.
TEST(CachingAllocator, SmallRequestsShareOneSlab) {
  CachingAllocatorOptions o;
  if (!InstallCachingAllocator(o)) GTEST_SKIP() << "caching allocator not installed here (sanitizer or opt-out)";
  ReleaseCachedMemory();  // no free blocks: the first request below misses
  const CachingAllocatorStats s0 = GetCachingAllocatorStats();
  at::Tensor a = at::full({25600}, 1.0f);  // 100 KiB (64 KiB units: 128 KiB)
  at::Tensor b = at::full({25600}, 2.0f);
  const CachingAllocatorStats s1 = GetCachingAllocatorStats();
  EXPECT_EQ(s1.mapped_blocks, s0.mapped_blocks + 1);
  EXPECT_EQ(s1.mapped_bytes - s0.mapped_bytes, o.slab_bytes);
  EXPECT_EQ(static_cast<char*>(b.data_ptr()), static_cast<char*>(a.data_ptr()) + (size_t(128) << 10));
  EXPECT_EQ(a.sum().item<double>(), 25600.0);  // the two do not overlap
  EXPECT_EQ(b.sum().item<double>(), 51200.0);
  // Below min_block_bytes: libtorch's default allocator, nothing counted.
  const at::Tensor tiny = at::ones({100});
  EXPECT_EQ(GetCachingAllocatorStats().live_bytes, s1.live_bytes);
  o.slab_bytes = 0;  // off: a small request alone is mapped
  InstallCachingAllocator(o);
  ReleaseCachedMemory();
  const size_t mapped = GetCachingAllocatorStats().mapped_bytes;
  const at::Tensor c = at::ones({25600});
  EXPECT_EQ(GetCachingAllocatorStats().mapped_bytes - mapped, size_t(128) << 10);
  o = CachingAllocatorOptions();
  o.max_cached_bytes = size_t(1) << 20;  // a cache that could not keep a slab's rest: no slab
  InstallCachingAllocator(o);
  ReleaseCachedMemory();
  const size_t mapped2 = GetCachingAllocatorStats().mapped_bytes;
  const at::Tensor d = at::ones({25600});
  EXPECT_EQ(GetCachingAllocatorStats().mapped_bytes - mapped2, size_t(128) << 10);
  o.slab_bytes = ~size_t(0);
  EXPECT_THROW(o.Check(), std::invalid_argument);
  InstallCachingAllocator();  // back to the defaults
}

TEST(CachingAllocator, PeakRssCanBeReset) {
  const bool caching = InstallCachingAllocator();
  EXPECT_GT(CurrentRssMiB(), 0);
  {
    at::Tensor t = at::ones({int64_t(64) << 20});  // 256 MiB, touched
    EXPECT_GE(PeakRssMiB(), CurrentRssMiB() - 1);
    EXPECT_GE(CurrentRssMiB(), 256);
  }
  const double high = PeakRssMiB();
  ReleaseCachedMemory();
  if (!ResetPeakRss()) GTEST_SKIP() << "no /proc/self/clear_refs";
  EXPECT_LE(PeakRssMiB(), CurrentRssMiB() + 64);
  // The freed 256 MiB went back to the kernel (with the caching allocator: on release),
  // so the restarted peak is well below the old one.
  if (caching) {
    EXPECT_LT(PeakRssMiB(), high - 200);
  }
}

}  // namespace
}  // namespace dedode::util
