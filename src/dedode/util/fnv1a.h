// FNV-1a, 64 bits (Fowler, Noll, Vo): a small stable hash, the same on every platform and
// standard library (unlike std::hash). Used for shard assignment, cache keys, name seeds
// and one half of the done-name digests of interop/h5_parts.h.
#pragma once

#include <cstdint>
#include <string_view>

namespace dedode::util {

inline uint64_t Fnv1a64(std::string_view text) {
  uint64_t h = 0xcbf29ce484222325ull;
  for (const unsigned char c : text) h = (h ^ c) * 0x100000001b3ull;
  return h;
}

}  // namespace dedode::util
