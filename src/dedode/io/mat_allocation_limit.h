// A per-thread ceiling on the size of each cv::Mat that OpenCV allocates, for bounding what
// an image decoder may allocate from a file's declared size (io/image.cc). Header checks
// (io/image_header.h) refuse absurd sizes first; this is the net under them: cv::imread
// creates the whole output Mat from the decoder's header before it reads any pixel data.
//
// Mechanism: at load time the library installs, as OpenCV's default Mat allocator, a
// forwarder to the previous default. While a ScopedMatAllocationLimit lives on a thread,
// the forwarder refuses (cv::Exception, StsNoMem) any Mat on that thread larger than the
// limit; otherwise it only forwards. Mats with their own allocator are not affected.
#pragma once

#include <cstddef>

namespace dedode::io {

class ScopedMatAllocationLimit {
 public:
  explicit ScopedMatAllocationLimit(size_t max_bytes);  // >= 1; nests: the tighter limit applies
  ~ScopedMatAllocationLimit();

  // The largest Mat (bytes) refused on this thread since construction; 0 if none. Decoders
  // that catch the exception (cv::imread does, in readData) still leave it here.
  double refused_bytes() const;
  ScopedMatAllocationLimit(const ScopedMatAllocationLimit&) = delete;
  ScopedMatAllocationLimit& operator=(const ScopedMatAllocationLimit&) = delete;

 private:
  size_t previous_;
  double previous_refused_;
};

// The limit in force on this thread (0 = none).
size_t MatAllocationLimit();

}  // namespace dedode::io
