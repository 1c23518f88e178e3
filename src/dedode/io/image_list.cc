#include "dedode/io/image_list.h"

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <stdexcept>

namespace dedode::io {

bool IsImageFileName(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  static const char* const kExtensions[] = {".jpg", ".jpeg", ".jpe", ".png", ".tif", ".tiff", ".webp", ".bmp", ".dib",
                                            ".pbm", ".pgm", ".ppm", ".pnm", ".pam", ".ras", ".sr", ".jp2", ".j2k", ".j2c",
                                            ".jpc"};
  for (const char* e : kExtensions)
    if (ext == e) return true;
  return false;
}

std::vector<std::string> ListImages(const std::string& dir) {
  namespace fs = std::filesystem;
  if (!fs::is_directory(dir)) throw std::runtime_error(dir + ": not a directory");
  std::vector<std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (!e.is_regular_file()) continue;
    if (IsImageFileName(e.path().string())) out.push_back(e.path().string());
  }
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace dedode::io
