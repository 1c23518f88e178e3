// Image dimensions from the first bytes of a file, without decoding: PNG (IHDR), JPEG
// (SOFn marker), BMP (BITMAPINFOHEADER and later), GIF (logical screen), WebP (VP8, VP8L,
// VP8X), PNM (P1-P6 text header). Used to refuse absurd images before any decoder
// allocates their pixels (io/image.cc). Formats not listed give "unknown" and are bounded
// by OpenCV's OPENCV_IO_MAX_IMAGE_PIXELS instead.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

namespace dedode::io {

struct ImageHeader {
  std::string format;  // "png", "jpeg", "bmp", "gif", "webp", "pnm"
  int64_t width = 0;   // as declared by the file (may be absurd: check before use)
  int64_t height = 0;
};

// Dimensions declared in `prefix` (the file's first bytes; 64 KiB is plenty for JPEG
// headers with large EXIF blocks). nullopt when the format is unknown or the header is
// cut off; throws std::runtime_error naming `source` when a known format's header is
// corrupt (zero or negative sizes).
std::optional<ImageHeader> ReadImageHeader(const std::string& prefix, const std::string& source);

}  // namespace dedode::io
