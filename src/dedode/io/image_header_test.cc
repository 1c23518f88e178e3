#include "dedode/io/image_header.h"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <array>
#include <stdexcept>
#include <utility>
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
  refused("P7\nWIDTH 8\nDEPTH 3\nMAXVAL 255\nENDHDR\n"s, "WIDTH, HEIGHT, DEPTH or MAXVAL missing");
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

// Files on which our header reading and OpenCV's decoders disagreed (found in review, each
// measured against cv::imread): where the file is decodable, the size must be OpenCV's;
// where a decoder would allocate far more than the file can hold, the read is refused.
std::string TiffWith(const std::vector<std::array<uint32_t, 3>>& entries) {  // {tag, type, value}
  std::string t = "II\x2A\x00"s + Le32(8) + Le16(uint32_t(entries.size()));
  const uint32_t data = 8 + 2 + 12 * uint32_t(entries.size()) + 4;
  for (const auto& e : entries) {
    const uint32_t v = e[2] == 0xDEAD ? data : e[2];
    t += Le16(e[0]) + Le16(e[1]) + Le32(1) + (e[1] == 3 ? Le16(v) + Le16(0) : Le32(v));
  }
  return t + Le32(0) + std::string(4096, '\0');
}

TEST(ImageHeader, ReadsSizesAsOpenCvDecodersDo) {
  const std::string dir = test::TempDir();
  auto opencv_size = [&](const std::string& name, const std::string& bytes) {
    test::WriteBytes(dir + "/" + name, bytes);
    const cv::Mat m = cv::imread(dir + "/" + name, cv::IMREAD_UNCHANGED);
    return std::pair<int64_t, int64_t>(m.cols, m.rows);
  };
  auto ours = [&](const std::string& bytes) {
    const auto h = ReadImageHeader(bytes, "x");
    EXPECT_TRUE(h);
    return h ? std::pair<int64_t, int64_t>(h->width, h->height) : std::pair<int64_t, int64_t>(0, 0);
  };
  // PGM: OpenCV's number reader eats the byte after a number, so '#' there is no comment;
  // comments also end at '\r'.
  for (const std::string& header : {"P5 64#16384\n64 255\n"s, "P5\n#c\r64 16384 255\n"s}) {
    SCOPED_TRACE(header);
    const std::string pgm = header + std::string(64 * 16384, '\x80');
    EXPECT_EQ(ours(pgm), opencv_size("a.pgm", pgm));
    EXPECT_EQ(ours(pgm), (std::pair<int64_t, int64_t>(64, 16384)));
  }
  // PAM with '\r' line ends.
  const std::string pam = "P7\rWIDTH 8\rHEIGHT 9\rDEPTH 3\rMAXVAL 255\rENDHDR\r"s + std::string(8 * 9 * 3, '\x10');
  EXPECT_EQ(ours(pam), opencv_size("a.pam", pam));
  EXPECT_EQ(ours(pam), (std::pair<int64_t, int64_t>(8, 9)));
  // TIFF: libtiff keeps the first copy of a repeated tag.
  const std::string dup = TiffWith({{256, 4, 16384}, {256, 4, 64}, {257, 4, 64}, {258, 3, 8}, {259, 3, 1},
                                    {262, 3, 1}, {273, 4, 0xDEAD}, {277, 3, 1}, {278, 4, 64}, {279, 4, 4096}});
  EXPECT_EQ(ours(dup).first, 16384);
  // A JPEG "FF 00" is two stuffing bytes, not a marker with a length.
  const std::string sof = "\xff\xc0\x00\x11\x08\x00\x30\x00\x40\x03\x01\x22\x00\x02\x11\x01\x03\x11\x01"s;
  EXPECT_EQ(ours("\xFF\xD8\xFF\x00\x00\x40"s + sof), (std::pair<int64_t, int64_t>(64, 48)));
  // A bare stream that is a VP8L header and also carries a VP8 key-frame signature: libwebp
  // tests VP8L first (16384 x 1653); the VP8 reading would have said 64 x 64.
  const std::string both = "\x2F\xFF\x3F\x9D\x01\x2A"s + Le16(64) + Le16(64) + std::string(30, '\0');
  EXPECT_EQ(ours(both), (std::pair<int64_t, int64_t>(16384, 1653)));
}

TEST(ImageHeader, HostileWorkBuffersAndTileGridsAreRefused) {
  const std::string dir = test::TempDir();
  auto refused = [&](const std::string& name, const std::string& bytes, std::initializer_list<const char*> needles) {
    SCOPED_TRACE(name);
    test::WriteBytes(dir + "/" + name, bytes);
    test::ExpectError<std::runtime_error>([&] { ReadImageRgb(dir + "/" + name); }, needles);
  };
  // 64 x 64 TIFFs of 4 KB whose decoder buffer would be 8192 x 8192 tiles (268 MB) or
  // 64 x 10^6 strips (256 MB).
  refused("tiles.tif",
          TiffWith({{256, 4, 64}, {257, 4, 64}, {258, 3, 8}, {259, 3, 1}, {262, 3, 1}, {277, 3, 1}, {322, 4, 8192},
                    {323, 4, 8192}, {324, 4, 0xDEAD}, {325, 4, 4096}}),
          {"tiles.tif", "decoding buffer of 67108864 pixels"});
  refused("strips.tif",
          TiffWith({{256, 4, 64}, {257, 4, 64}, {258, 3, 8}, {259, 3, 32773}, {262, 3, 1}, {273, 4, 0xDEAD},
                    {277, 3, 1}, {278, 4, 1000000}, {279, 4, 4096}}),
          {"strips.tif", "decoding buffer of 64000000 pixels"});
  // A TIFF that is fine: the same with 64 x 64 tiles.
  test::WriteBytes(dir + "/ok.tif", TiffWith({{256, 4, 64}, {257, 4, 64}, {258, 3, 8}, {259, 3, 1}, {262, 3, 1},
                                              {277, 3, 1}, {322, 4, 64}, {323, 4, 64}, {324, 4, 0xDEAD},
                                              {325, 4, 4096}}));
  EXPECT_EQ(ReadImageRgb(dir + "/ok.tif").cols, 64);
  // An 81-byte J2K declaring 255 x 257 pixels in 1 x 1 tiles: OpenJPEG callocs 373 MB.
  auto j2k = [](uint32_t tile) {
    std::string j = "\xFF\x4F\xFF\x51\x00\x29\x00\x00"s + Be32(255) + Be32(257) + Be32(0) + Be32(0) + Be32(tile) +
                    Be32(tile) + Be32(0) + Be32(0) + "\x00\x01\x07\x01\x01"s;
    j += "\xFF\x52\x00\x0C\x00\x00\x00\x01\x00\x00\x04\x04\x00\x01"s + "\xFF\x5C\x00\x04\x40\x40"s;
    return j + "\xFF\x90\x00\x0A\x00\x00"s + Be32(0) + "\x00\x01\xFF\x93\xFF\xD9"s;
  };
  refused("tiles.j2k", j2k(1), {"tiles.j2k", "65535 tiles declared"});
  EXPECT_TRUE(ReadImageHeader(j2k(512), "one_tile.j2k"));
  // The bare VP8L / VP8 stream above: 16384 x 1653 in 40 bytes.
  refused("both.webp", "\x2F\xFF\x3F\x9D\x01\x2A"s + Le16(64) + Le16(64) + std::string(30, '\0'),
          {"both.webp", "16384x1653", "only 40 bytes"});
  // "DICM" at 128 is refused even when the file also passes our (looser) WebP test.
  refused("dicom.webp", "\x2F\x10\x00\x00\x00"s + std::string(123, '\0') + "DICM" + std::string(64, '\0'),
          {"dicom.webp", "DICOM"});
  // PAM keys: longer than 8 characters, or twice.
  refused("long.pam", "P7\nWIDTHWIDTH 8\nHEIGHT 8\nDEPTH 3\nMAXVAL 255\nENDHDR\n"s + std::string(192, '\0'),
          {"long.pam", "longer than 8"});
  refused("twice.pam", "P7\nWIDTH 8\nWIDTH 9\nHEIGHT 8\nDEPTH 3\nMAXVAL 255\nENDHDR\n"s + std::string(192, '\0'),
          {"twice.pam", "WIDTH twice"});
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
