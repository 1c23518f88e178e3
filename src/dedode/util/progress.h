// Progress line for long loops (evaluation, training) on stderr.
#pragma once

#include <cstdint>
#include <string>

namespace dedode::util {

// "h:mm:ss" or "m:ss" for a duration in seconds.
std::string FormatDuration(double seconds);

// "[  123/1500]   8.2%  elapsed 0:42  ETA 7:51  <extra>".
std::string ProgressLine(int64_t done, int64_t total, double elapsed_s, const std::string& extra);

}  // namespace dedode::util
