// Listing the images of a folder.
#pragma once

#include <string>
#include <vector>

namespace dedode::io {

// Whether the file name has the extension (any case) of a format ReadImageRgb reads
// (io/image_header.h): JPEG, PNG, TIFF, WebP, BMP, PNM / PAM, Sun raster, JPEG 2000.
bool IsImageFileName(const std::string& path);

// The images (IsImageFileName) under a directory, recursively, sorted by path. Throws
// std::runtime_error when `dir` is not a directory.
std::vector<std::string> ListImages(const std::string& dir);

}  // namespace dedode::io
