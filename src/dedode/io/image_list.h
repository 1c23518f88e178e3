// Listing the images of a folder.
#pragma once

#include <string>
#include <vector>

namespace dedode::io {

// Whether the file name has the extension (any case) of a format ReadImageRgb reads
// (io/image_header.h): JPEG, PNG, TIFF, WebP, BMP, PNM / PAM, Sun raster, JPEG 2000.
bool IsImageFileName(const std::string& path);

// The images (IsImageFileName) under a directory, recursively, sorted by path: what
// `extract` and `sfm` read. Throws std::runtime_error when `dir` is not a directory.
std::vector<std::string> ListImages(const std::string& dir);

// The jpg / jpeg / png files (any case) under a directory, recursively, sorted by path:
// the photo sets of training, `synth` textures and `eval --synthetic-from`, which pick
// photos by their index in this list (held-out splits, seeds), so the list must not
// change when a folder also holds other formats. Throws like ListImages.
std::vector<std::string> ListPhotos(const std::string& dir);

}  // namespace dedode::io
