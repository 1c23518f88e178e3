// Wall-clock timing helper shared by the pipeline, the engine and the CLI.
#pragma once

#include <chrono>

namespace dedode::util {

using Clock = std::chrono::steady_clock;

// Milliseconds elapsed since `t0`.
inline double MsSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

}  // namespace dedode::util
