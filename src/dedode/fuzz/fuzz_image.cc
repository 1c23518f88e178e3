// libFuzzer target: the image loading path (header checks, OpenCV decode, channel and
// depth handling; io/image.h ReadImageRgb), the PIL-exact resize of what it returns, and
// the EXIF focal-length reader (interop/exif_focal.h) on the same bytes.
#include <cstdint>
#include <stdexcept>

#include "dedode/fuzz/fuzz_input.h"
#include "dedode/io/image.h"
#include "dedode/interop/exif_focal.h"
#include "dedode/io/image_header.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    (void)dedode::io::ReadImageHeader(std::string(reinterpret_cast<const char*>(data), size), "fuzz");
  } catch (const std::exception&) {}
  if (const auto exif = dedode::interop::ParseExifFocal(std::string(reinterpret_cast<const char*>(data), size)))
    (void)dedode::interop::FocalLengthPixels(*exif, 4000, 3000);
  try {
    dedode::io::ImageReadOptions o;
    o.max_pixels = 4096LL * 4096;  // keep each execution small
    const cv::Mat rgb = dedode::io::ReadImageRgb(dedode::fuzz::WriteInput(data, size, "input.img"), o);
    (void)dedode::io::ResizeBicubicPil(rgb, 32, 24);
  } catch (const std::exception&) {}
  return 0;
}
