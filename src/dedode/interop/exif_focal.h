// The focal length a photo's EXIF data implies, in pixels, for COLMAP camera priors (as
// COLMAP's Bitmap::ExifFocalLength: the 35 mm equivalent first, else the focal length in
// mm with the focal-plane resolution). Our own bounded reader of the JPEG APP1 "Exif"
// segment and its TIFF IFDs: every offset and count is checked against the segment, so a
// hostile file gives "no focal length", never a crash.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

namespace dedode::interop {

struct ExifFocal {
  double focal_mm = 0;               // FocalLength (0x920A), 0 if absent
  double focal_35mm = 0;             // FocalLengthIn35mmFilm (0xA405), 0 if absent
  double plane_x_resolution = 0;     // FocalPlaneXResolution (0xA20E) in pixels per unit
  int plane_resolution_unit = 2;     // FocalPlaneResolutionUnit (0xA210): 2 inch, 3 cm, 4 mm, 5 um
  int64_t pixel_x = 0, pixel_y = 0;  // PixelXDimension / PixelYDimension (0xA002 / 0xA003), 0 if absent
};

// The EXIF fields of a JPEG held in memory; nullopt when there is no readable EXIF block.
std::optional<ExifFocal> ParseExifFocal(const std::string& jpeg_bytes);
// The same for a file (reads at most its first 1 MiB; nullopt for non-JPEG files).
std::optional<ExifFocal> ReadExifFocal(const std::string& path);

// Focal length in pixels of a `width` x `height` image (as decoded, possibly resized or
// rotated) from its EXIF fields: f35 / 36 mm * max(width, height); else focal_mm times the
// focal-plane pixels per mm, scaled by max(width, height) / max(pixel_x, pixel_y).
// nullopt when the fields do not determine it.
std::optional<double> FocalLengthPixels(const ExifFocal& exif, int64_t width, int64_t height);

}  // namespace dedode::interop
