#include "dedode/io/image_list.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <stdexcept>

#include "dedode/util/test_util.h"

namespace dedode::io {
namespace {

TEST(ImageList, ListsEveryReadableFormatRecursivelyAndSorted) {
  const std::string dir = test::TempDir();
  std::filesystem::create_directories(dir + "/sub");
  for (const char* name : {"b.tif", "a.JPG", "c.webp", "sub/d.png", "e.txt", "f.exr", "g.hdr", "h.jp2", "i.Pgm",
                           "README", "j.jpeg.bak"})
    test::WriteBytes(dir + "/" + name, "x");
  std::vector<std::string> rel;
  for (const auto& p : ListImages(dir)) rel.push_back(std::filesystem::relative(p, dir).string());
  EXPECT_EQ(rel, (std::vector<std::string>{"a.JPG", "b.tif", "c.webp", "h.jp2", "i.Pgm", "sub/d.png"}));
  EXPECT_TRUE(IsImageFileName("x/y.TIFF"));
  EXPECT_FALSE(IsImageFileName("x/y.exr"));  // refused by the reader (floating point)
  EXPECT_FALSE(IsImageFileName("jpg"));
  EXPECT_THROW(ListImages(dir + "/e.txt"), std::runtime_error);
  // Photo sets (training, synth textures) keep to jpg / jpeg / png, so their index-based
  // splits do not move when a folder also holds other formats.
  rel.clear();
  for (const auto& p : ListPhotos(dir)) rel.push_back(std::filesystem::relative(p, dir).string());
  EXPECT_EQ(rel, (std::vector<std::string>{"a.JPG", "sub/d.png"}));
}

}  // namespace
}  // namespace dedode::io
