// Image dimensions from a file's header, without decoding, for every format OpenCV 4.6's
// cv::imread can pick for a file (its decoders are tried in this order, each on its own
// signature, and so are ours): BMP, JPEG (SOFn marker), WebP (RIFF container, or a bare
// VP8 / VP8L / VP8X stream, which libwebp also accepts), Sun raster, PNM (P1-P6), PAM (P7),
// TIFF and BigTIFF (first directory), PNG (IHDR), JPEG 2000 (J2K codestream, or the
// codestream box of a JP2 file). GIF is recognised too (OpenCV 4.6 has no decoder for it).
//
// The formats OpenCV would decode but dedode refuses before decoding: Radiance HDR, PFM and
// OpenEXR (floating-point pixels, which dedode does not read), DICOM (GDCM) and NITF / DTED
// (GDAL). Their decoders allocate outside our bounds, and none is an SfM input.
//
// Used to refuse absurd images before any decoder allocates their pixels (io/image.cc).
#pragma once

#include <cstdint>
#include <optional>
#include <string>

namespace dedode::io {

// The formats dedode reads, for error messages.
inline constexpr const char* kReadableImageFormats = "JPEG, PNG, TIFF, WebP, BMP, PNM / PAM, Sun raster and JPEG 2000";

struct ImageHeader {
  std::string format;  // "bmp", "jpeg", "webp", "sun raster", "pnm", "pam", "tiff", "png", "jpeg 2000", "gif"
  int64_t width = 0;   // as declared by the file (may be absurd: check before use)
  int64_t height = 0;
  double work_pixels = 0;  // pixels of the decoder's work buffer, where it is sized by other
                           // fields than the image's (TIFF tiles / strips); 0 = none
};

// Dimensions declared by the file whose complete contents are `bytes`. nullopt when no
// format's signature matches. Throws std::runtime_error naming `source` when a recognised
// format is refused (see above), or its header is corrupt (zero or negative sizes, too
// many channels) or cut off.
std::optional<ImageHeader> ReadImageHeader(const std::string& bytes, const std::string& source);

// The same for the file `path` of `file_size` bytes, read lazily in 64 KiB blocks (a TIFF
// directory may sit at the end of the file; JPEG metadata may fill megabytes). A header
// not found within the first 16 MiB read counts as cut off.
std::optional<ImageHeader> ReadImageHeaderFromFile(const std::string& path, int64_t file_size);

}  // namespace dedode::io
