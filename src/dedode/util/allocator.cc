#include "dedode/util/allocator.h"

#include <malloc.h>
#include <cstdlib>
#include <sys/resource.h>

namespace dedode::util {

void KeepFreedMemory() {
  if (const char* e = std::getenv("DEDODE_DEFAULT_MALLOC"); e && *e == '1') return;  // opt out
#ifdef M_MMAP_THRESHOLD
  mallopt(M_MMAP_THRESHOLD, 1 << 30);  // serve up to 1 GiB from the heap, not fresh mmaps
  mallopt(M_TRIM_THRESHOLD, 1 << 30);  // keep up to 1 GiB of freed heap for reuse
#endif
}

double PeakRssMiB() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return double(u.ru_maxrss) / 1024.0;  // ru_maxrss is in KiB on Linux
}

}  // namespace dedode::util
