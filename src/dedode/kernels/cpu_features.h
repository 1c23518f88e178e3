// Runtime CPU feature checks for the hand-vectorised kernels (their AVX-512 code is
// compiled with function target attributes and chosen at run time).
#pragma once

namespace dedode::kernels {

// True when this x86-64 CPU runs AVX-512F.
inline bool CpuHasAvx512F() {
#if defined(__GNUC__) && defined(__x86_64__)
  static const bool have = __builtin_cpu_supports("avx512f");
  return have;
#else
  return false;
#endif
}

}  // namespace dedode::kernels
