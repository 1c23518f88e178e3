#include "dedode/io/image_header.h"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <stdexcept>
#include <string>
#include <vector>

#include "dedode/io/image.h"
#include "dedode/util/test_util.h"

namespace dedode::io {
namespace {

using namespace std::string_literals;

std::string Le16(uint32_t v) { return {char(v), char(v >> 8)}; }
std::string Le32(uint32_t v) { return Le16(v) + Le16(v >> 16); }
std::string Be32(uint32_t v) { return {char(v >> 24), char(v >> 16), char(v >> 8), char(v)}; }

// Every format OpenCV writes here: the header we parse gives the size OpenCV decodes,
// from the file (read lazily) and from the whole bytes, and ReadImageRgb reads it.
TEST(ImageHeader, AgreesWithOpenCvOnEveryFormatItWrites) {
  const std::string dir = test::TempDir();
  cv::Mat bgr(203, 307, CV_8UC3);  // > 64 KiB uncompressed: a TIFF directory lands past the first block
  cv::randu(bgr, 0, 256);
  cv::Mat grey;
  cv::extractChannel(bgr, grey, 1);
  cv::Mat bgr16;
  bgr.convertTo(bgr16, CV_16UC3, 257.0);
  struct Case {
    std::string name, format;
    cv::Mat image;
    std::vector<int> params;
  };
  const std::vector<Case> cases = {
      {"a.bmp", "bmp", bgr, {}},
      {"a.jpg", "jpeg", bgr, {}},
      {"a.png", "png", bgr16, {}},
      {"a.tif", "tiff", bgr, {cv::IMWRITE_TIFF_COMPRESSION, 1}},  // uncompressed
      {"b.tif", "tiff", bgr16, {}},
      {"a.webp", "webp", bgr, {cv::IMWRITE_WEBP_QUALITY, 90}},
      {"b.webp", "webp", bgr, {cv::IMWRITE_WEBP_QUALITY, 101}},  // lossless (VP8L)
      {"a.ras", "sun raster", bgr, {}},
      {"a.ppm", "pnm", bgr, {}},
      {"a.pgm", "pnm", grey, {}},
      {"a.pam", "pam", bgr, {}},
      {"a.jp2", "jpeg 2000", bgr, {}},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    const std::string path = dir + "/" + c.name;
    ASSERT_TRUE(cv::imwrite(path, c.image, c.params));
    const std::string bytes = test::ReadBytes(path);
    for (const auto& h : {ReadImageHeaderFromFile(path, int64_t(bytes.size())), ReadImageHeader(bytes, path)}) {
      ASSERT_TRUE(h.has_value());
      EXPECT_EQ(h->format, c.format);
      EXPECT_EQ(h->width, 307);
      EXPECT_EQ(h->height, 203);
    }
    const cv::Mat rgb = ReadImageRgb(path);
    EXPECT_EQ(rgb.cols, 307);
    EXPECT_EQ(rgb.rows, 203);
  }
}

TEST(ImageHeader, BigTiffAndBothByteOrders) {
  // BigTIFF, little endian: header, then at 16 a directory of two entries.
  auto le64 = [](uint64_t v) { return Le32(uint32_t(v)) + Le32(uint32_t(v >> 32)); };
  std::string t = "II\x2B\x00"s + Le16(8) + Le16(0) + le64(16) + le64(2);
  t += Le16(256) + Le16(3) + le64(1) + le64(40);  // ImageWidth, SHORT
  t += Le16(257) + Le16(16) + le64(1) + le64(30);  // ImageLength, LONG8
  auto h = ReadImageHeader(t, "big.tif");
  ASSERT_TRUE(h);
  EXPECT_EQ(h->format, "tiff");
  EXPECT_EQ(h->width, 40);
  EXPECT_EQ(h->height, 30);
  // Classic TIFF, big endian: a SHORT value sits in the first two bytes of its field.
  std::string m = "MM\x00\x2A"s + Be32(8) + "\x00\x02"s;
  m += "\x01\x00\x00\x03"s + Be32(1) + "\x00\x50\x00\x00"s;  // width 80
  m += "\x01\x01\x00\x04"s + Be32(1) + Be32(60);              // height 60
  h = ReadImageHeader(m, "mm.tif");
  ASSERT_TRUE(h);
  EXPECT_EQ(h->width, 80);
  EXPECT_EQ(h->height, 60);
}

// Found by the CI fuzz smoke (fuzz_image): 66 bytes that libwebp takes for a bare VP8L
// stream (no RIFF container) of 11604 x 13710 pixels; cv::imread allocated 477 MB for it.
TEST(ImageHeader, ABareWebPStreamIsBounded) {
  const std::string path = test::TestData("io/testdata/hostile/bare_vp8l_stream.webp");
  const std::string bytes = test::ReadBytes(path);
  ASSERT_EQ(bytes.size(), 66u);
  const auto h = ReadImageHeader(bytes, path);
  ASSERT_TRUE(h);
  EXPECT_EQ(h->format, "webp");
  EXPECT_EQ(h->width, 11604);
  EXPECT_EQ(h->height, 13710);  // x 3 channels: the 477,272,520 bytes OpenCV asked for
  test::ExpectError<std::runtime_error>([&] { ReadImageRgb(path); }, {"bare_vp8l_stream.webp", "only 66 bytes"});
}

TEST(ImageHeader, RefusedFormatsCorruptHeadersAndUnknownBytes) {
  auto refused = [](const std::string& bytes, const char* needle) {
    SCOPED_TRACE(needle);
    test::ExpectError<std::runtime_error>([&] { ReadImageHeader(bytes, "x.img"); }, {"x.img", needle});
  };
  refused("#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 8 +X 8\n"s, "Radiance HDR (floating-point) files are not supported");
  refused("PF\n8 8\n-1\n"s + std::string(768, '\0'), "PFM (floating-point) files are not supported");
  refused("\x76\x2F\x31\x01\x02\x00\x00\x00"s + std::string(64, '\0'), "OpenEXR");
  refused(std::string(128, '\0') + "DICM" + std::string(64, '\0'), "DICOM");
  refused("NITF02.10"s + std::string(300, ' '), "NITF");
  refused("P7\nWIDTH 8\nDEPTH 3\nMAXVAL 255\nENDHDR\n"s, "WIDTH, HEIGHT or DEPTH missing");
  refused("P7\nWIDTH 8\nHEIGHT 8\nDEPTH 9\nMAXVAL 255\nENDHDR\n"s, "9 channels declared");
  refused("P6\n0 10\n255\n"s, "declares 0x10 pixels");
  refused("II\x2A\x00"s + Le32(8) + Le16(1) + Le16(256) + Le16(3) + Le32(1) + Le32(16), "no ImageWidth / ImageLength");
  // J2K codestream: SOC, SIZ with 5 components.
  std::string j2k = "\xFF\x4F\xFF\x51\x00\x2F\x00\x00"s + Be32(64) + Be32(64) + Be32(0) + Be32(0) + Be32(64) +
                    Be32(64) + Be32(0) + Be32(0) + "\x00\x05"s + std::string(20, '\0');
  refused(j2k, "5 channels declared");
  refused("\xFF\xD8\xFF\xE0\x00\x10JFIF"s, "cut off");  // SOI, APP0 cut short
  refused("\xFF\xD8\xFF\xDA\x00\x04\x00\x00"s, "before any frame header");
  refused("RIFF\x10\x00\x00\x00WEBPXXXX"s + std::string(16, '\0'), "unknown first chunk");
  EXPECT_FALSE(ReadImageHeader("this is not an image", "x.txt"));
  EXPECT_FALSE(ReadImageHeader("GIF", "x.txt"));
  EXPECT_FALSE(ReadImageHeader("", "x.txt"));
}

// A TIFF directory or JPEG frame header further in than we read is refused as cut off,
// not looked for without end (16 MiB).
TEST(ImageHeader, ReadsFilesLazilyUpToALimit) {
  const std::string dir = test::TempDir();
  std::string t = "II\x2A\x00"s + Le32(20u << 20) + std::string((20u << 20) - 8, '\0');
  t += Le16(2) + Le16(256) + Le16(3) + Le32(1) + Le32(50) + Le16(257) + Le16(3) + Le32(1) + Le32(40);
  test::WriteBytes(dir + "/far.tif", t);
  // In memory the whole file is there ...
  const auto h = ReadImageHeader(t, "far.tif");
  ASSERT_TRUE(h);
  EXPECT_EQ(h->width, 50);
  // ... from the file, only the first block and the directory's block are read.
  const auto f = ReadImageHeaderFromFile(dir + "/far.tif", int64_t(t.size()));
  ASSERT_TRUE(f);
  EXPECT_EQ(f->height, 40);
  // A JPEG whose 20 MiB of bytes before the frame header are skipped byte by byte.
  std::string j = "\xFF\xD8\xFF\xE0\x00\x04xy"s + std::string(20u << 20, 'a') +
                  "\xff\xc0\x00\x11\x08\x00\x10\x00\x10\x03\x01\x22\x00\x02\x11\x01\x03\x11\x01"s;
  test::WriteBytes(dir + "/far.jpg", j);
  test::ExpectError<std::runtime_error>([&] { ReadImageHeaderFromFile(dir + "/far.jpg", int64_t(j.size())); },
                                        {"far.jpg", "cut off", "16 MiB"});
}

}  // namespace
}  // namespace dedode::io
