#include "dedode/util/progress.h"

#include <cstdio>

namespace dedode::util {

std::string FormatDuration(double s) {
  char buf[32];
  const long t = long(s + 0.5);
  if (t >= 3600)
    std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", t / 3600, (t / 60) % 60, t % 60);
  else
    std::snprintf(buf, sizeof buf, "%ld:%02ld", t / 60, t % 60);
  return buf;
}

std::string ProgressLine(int64_t done, int64_t total, double elapsed, const std::string& extra) {
  char buf[160];
  const double frac = total ? double(done) / double(total) : 1.0;
  const double eta = done ? elapsed / double(done) * double(total - done) : 0.0;
  std::snprintf(buf, sizeof buf, "[%5lld/%lld] %5.1f%%  elapsed %s  ETA %s", static_cast<long long>(done),
                static_cast<long long>(total), 100 * frac, FormatDuration(elapsed).c_str(),
                done ? FormatDuration(eta).c_str() : "?");
  return std::string(buf) + (extra.empty() ? "" : "  " + extra);
}

}  // namespace dedode::util
