#include "dedode/interop/exif_focal.h"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include <string>
#include <vector>

namespace dedode::interop {
namespace {

// A TIFF block (byte order `le`) with IFD0 -> Exif IFD holding the given entries:
// (tag, type, value) for SHORT/LONG, rationals as (tag, 5, numerator, denominator).
struct Tag {
  uint16_t tag, type;
  uint32_t a, b = 1;
};

std::string Tiff(bool le, const std::vector<Tag>& tags) {
  std::string t;
  auto u16 = [&](uint32_t v) {
    if (le) {
      t += char(v & 255);
      t += char(v >> 8 & 255);
    } else {
      t += char(v >> 8 & 255);
      t += char(v & 255);
    }
  };
  auto u32 = [&](uint32_t v) {
    if (le) {
      u16(v & 0xFFFF);
      u16(v >> 16);
    } else {
      u16(v >> 16);
      u16(v & 0xFFFF);
    }
  };
  t += le ? "II" : "MM";
  u16(42);
  u32(8);
  // IFD0: one entry, the Exif IFD pointer, at offset 8 + 2 + 12 + 4 = 26.
  u16(1);
  u16(0x8769);
  u16(4);
  u32(1);
  u32(26);
  u32(0);
  // Exif IFD; rationals after it.
  const uint32_t data = 26 + 2 + 12 * uint32_t(tags.size()) + 4;
  u16(static_cast<uint32_t>(tags.size()));
  uint32_t next = data;
  for (const Tag& g : tags) {
    u16(g.tag);
    u16(g.type);
    u32(1);
    if (g.type == 5) {
      u32(next);
      next += 8;
    } else if (g.type == 3) {
      u16(g.a);
      u16(0);
    } else {
      u32(g.a);
    }
  }
  u32(0);
  for (const Tag& g : tags)
    if (g.type == 5) {
      u32(g.a);
      u32(g.b);
    }
  return t;
}

// A real JPEG (OpenCV) with an APP1 Exif segment inserted after SOI.
std::string JpegWithExif(const std::string& tiff) {
  std::vector<uchar> jpg;
  cv::imencode(".jpg", cv::Mat(16, 24, CV_8UC3, cv::Scalar(10, 20, 30)), jpg);
  const std::string body = std::string("Exif\0\0", 6) + tiff;
  const size_t len = body.size() + 2;
  std::string app1 = "\xFF\xE1";
  app1 += char(len >> 8);
  app1 += char(len & 255);
  return std::string(jpg.begin(), jpg.begin() + 2) + app1 + body + std::string(jpg.begin() + 2, jpg.end());
}

TEST(ExifFocal, ThirtyFiveMillimetreEquivalentInBothByteOrders) {
  for (bool le : {true, false}) {
    const auto x = ParseExifFocal(JpegWithExif(Tiff(le, {{0xA405, 3, 28}, {0x920A, 5, 45, 10}})));
    ASSERT_TRUE(x.has_value()) << le;
    EXPECT_EQ(x->focal_35mm, 28);
    EXPECT_DOUBLE_EQ(x->focal_mm, 4.5);
    EXPECT_DOUBLE_EQ(*FocalLengthPixels(*x, 4000, 3000), 28.0 / 36.0 * 4000);
  }
}

TEST(ExifFocal, FocalPlaneResolutionScaledToTheDecodedSize) {
  // 50 mm, 4000 px per 25.4 mm (inch), sensor image 6000 x 4000, decoded at 1500 x 1000.
  const auto x = ParseExifFocal(JpegWithExif(
      Tiff(true, {{0x920A, 5, 50, 1}, {0xA20E, 5, 4000, 1}, {0xA210, 3, 2}, {0xA002, 4, 6000}, {0xA003, 4, 4000}})));
  ASSERT_TRUE(x.has_value());
  EXPECT_NEAR(*FocalLengthPixels(*x, 1500, 1000), 50 * 4000 / 25.4 * 0.25, 1e-9);
  ExifFocal no_plane = *x;
  no_plane.plane_x_resolution = 0;
  EXPECT_FALSE(FocalLengthPixels(no_plane, 1500, 1000).has_value());
}

TEST(ExifFocal, NoOrBrokenExifGivesNothing) {
  std::vector<uchar> jpg;
  cv::imencode(".jpg", cv::Mat(8, 8, CV_8UC1, cv::Scalar(0)), jpg);
  EXPECT_FALSE(ParseExifFocal(std::string(jpg.begin(), jpg.end())).has_value());
  EXPECT_FALSE(ParseExifFocal("not a jpeg").has_value());
  const std::string good = JpegWithExif(Tiff(true, {{0xA405, 3, 28}}));
  // Every truncation and a corrupted Exif IFD offset: no crash, no focal length.
  const size_t app1_end = 4 + (size_t(uchar(good[4])) << 8 | uchar(good[5]));
  for (size_t n = 0; n < app1_end; ++n) {
    const auto x = ParseExifFocal(good.substr(0, n));
    if (x) {
      EXPECT_EQ(x->focal_35mm, 0) << n;
    }
  }
  std::string bad_offset = good;
  bad_offset[2 + 4 + 6 + 8 + 2 + 8] = char(0xF0);  // the Exif IFD pointer's low byte (little endian)
  const auto y = ParseExifFocal(bad_offset);
  EXPECT_FALSE(y.has_value() && y->focal_35mm > 0);
}

}  // namespace
}  // namespace dedode::interop
