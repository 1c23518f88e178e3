// Runtime CPU feature checks for the hand-vectorised kernels (their AVX-512 code is
// compiled with function target attributes and chosen at run time).
#pragma once

#include <atomic>

namespace dedode::kernels {

namespace internal {
// Tests set this to false to run the portable code paths on an AVX-512 machine.
inline std::atomic<bool>& Avx512Allowed() {
  static std::atomic<bool> allowed{true};
  return allowed;
}
}  // namespace internal

// True when this x86-64 CPU runs AVX-512F (and the tests have not switched it off).
inline bool CpuHasAvx512F() {
#if defined(__GNUC__) && defined(__x86_64__)
  static const bool have = __builtin_cpu_supports("avx512f");
  return have && internal::Avx512Allowed().load(std::memory_order_relaxed);
#else
  return false;
#endif
}

}  // namespace dedode::kernels
