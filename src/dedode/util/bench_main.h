// Benchmarks only (not installed): the common main of the Google Benchmark binaries. As the
// CLI: the caching allocator (no page faults per iteration) and every core unless
// DEDODE_THREADS=N says otherwise (`dedode --threads 0`).
#pragma once

#include <ATen/Parallel.h>
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cstdlib>
#include <string>
#include <thread>

#include "dedode/util/allocator.h"

namespace dedode::util {

inline int RunBenchmarks(int argc, char** argv) {
  InstallCachingAllocator();
  const char* threads = std::getenv("DEDODE_THREADS");
  at::set_num_threads(threads ? std::max(1, std::atoi(threads))
                              : int(std::max(1u, std::thread::hardware_concurrency())));
  benchmark::AddCustomContext("threads", std::to_string(at::get_num_threads()));
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  return 0;
}

}  // namespace dedode::util
