// Listing the images of a folder.
#pragma once

#include <string>
#include <vector>

namespace dedode::io {

// Photos (jpg/jpeg/png, any case) under a directory, recursively, sorted by path. Throws
// std::runtime_error when `dir` is not a directory.
std::vector<std::string> ListImages(const std::string& dir);

}  // namespace dedode::io
