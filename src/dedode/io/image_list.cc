#include "dedode/io/image_list.h"

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <stdexcept>

namespace dedode::io {

namespace {

std::string LowerExtension(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return ext;
}

}  // namespace

bool IsImageFileName(const std::string& path) {
  const std::string ext = LowerExtension(path);
  static const char* const kExtensions[] = {".jpg", ".jpeg", ".jpe", ".png", ".tif", ".tiff", ".webp", ".bmp", ".dib",
                                            ".pbm", ".pgm", ".ppm", ".pnm", ".pam", ".ras", ".sr", ".jp2", ".j2k", ".j2c",
                                            ".jpc"};
  for (const char* e : kExtensions)
    if (ext == e) return true;
  return false;
}

namespace {

std::vector<std::string> List(const std::string& dir, bool (*keep)(const std::string&)) {
  namespace fs = std::filesystem;
  if (!fs::is_directory(dir)) throw std::runtime_error(dir + ": not a directory");
  std::vector<std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file() && keep(e.path().string())) out.push_back(e.path().string());
  std::sort(out.begin(), out.end());
  return out;
}

bool IsPhotoFileName(const std::string& path) {
  const std::string ext = LowerExtension(path);
  return ext == ".jpg" || ext == ".jpeg" || ext == ".png";
}

}  // namespace

std::vector<std::string> ListImages(const std::string& dir) { return List(dir, IsImageFileName); }

std::vector<std::string> ListPhotos(const std::string& dir) { return List(dir, IsPhotoFileName); }

}  // namespace dedode::io
