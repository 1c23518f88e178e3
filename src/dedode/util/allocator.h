// Host memory for inference. Activations here are tens to hundreds of MB and have the
// same sizes on every image; glibc returns such blocks to the kernel when they are freed
// and every new tensor is page-faulted in again, which made inference spend most of its
// time in the kernel (measured: 3-12x slower 1x1 convolutions).
//
// InstallCachingAllocator() replaces libtorch's CPU allocator with a caching one: blocks
// of at least `min_block_bytes` are mapped once (transparent huge pages requested; small
// ones are carved from `slab_bytes` mappings, as a 4 KiB page fault costs ~12 us on our VM
// and a 2 MiB one ~1 ms for 512x the memory), kept
// when freed (merged with free neighbours) and handed out again: whole to requests of
// about the same size, split for smaller ones (best fit); the free blocks it keeps are
// bounded by `max_cached_bytes`. Smaller requests go to libtorch's default
// allocator. (PyTorch's CUDA caching allocator follows the same idea on the GPU.)
#pragma once

#include <cstddef>

namespace dedode::util {

struct CachingAllocatorOptions {
  size_t min_block_bytes = size_t(1) << 10;  // smaller requests use libtorch's default allocator; blocks are
                                             // whole 4 KiB pages (64 KiB left match-pairs' small tensors in
                                             // the malloc heap, whose fragments grew ~2 KiB per pair)
  double max_slack = 0.25;  // a free block is taken whole by requests >= its size / (1 + slack), else split
  size_t max_cached_bytes = size_t(2) << 30;  // free blocks kept at most, largest unmapped first (1 GiB refaulted the
                                              // bf16 pipeline: +0.4 s per 784x784 image)
  bool huge_pages = true;                     // madvise(MADV_HUGEPAGE) on new blocks (fewer page faults)
  size_t slab_bytes = size_t(32) << 20;       // a request under slab_bytes / 8 that no free block holds maps this
                                              // much and splits it (huge pages for the small weights too; 0 = off)
  void Check() const;                         // throws std::invalid_argument naming the bad option
};

// feature::Extractor installs it with the defaults when it is built (ExtractorOptions::
// caching_allocator, default on), so inference users need no call of their own. Call it
// yourself to choose options, ideally at start-up before the first large tensor (tensors
// allocated before stay valid: each is freed by the allocator that made it). Later calls
// only update the options. Not installed (returns false) when DEDODE_DEFAULT_MALLOC=1 is
// set, under AddressSanitizer (it must see every heap block) or off Linux.
bool InstallCachingAllocator(const CachingAllocatorOptions& options = {});

// Installs it with the default options unless it is installed already (then its options
// stay); false where InstallCachingAllocator would not install it.
bool EnsureCachingAllocator();
bool CachingAllocatorInstalled();

// Unmaps every cached free block (live tensors are untouched), like torch.cuda.empty_cache.
void ReleaseCachedMemory();

struct CachingAllocatorStats {
  size_t live_bytes = 0;       // in blocks held by tensors
  size_t cached_bytes = 0;     // in free blocks kept for reuse
  size_t peak_live_bytes = 0;  // largest live_bytes since install or ResetPeakLiveBytes()
  size_t hits = 0, misses = 0;
  size_t mapped_blocks = 0, mapped_bytes = 0;  // mmap calls and their bytes since install (new pages, faulted
                                               // in when first used; a slab's unused rest is not)
};
CachingAllocatorStats GetCachingAllocatorStats();

// Restarts peak_live_bytes at the current live_bytes (to measure one stage's working set).
void ResetPeakLiveBytes();

}  // namespace dedode::util
