#include "dedode/io/image_header.h"

#include <cctype>
#include <cstring>
#include <stdexcept>

namespace dedode::io {
namespace {

uint32_t Be32(const std::string& b, size_t o) {
  return uint32_t(uint8_t(b[o])) << 24 | uint32_t(uint8_t(b[o + 1])) << 16 | uint32_t(uint8_t(b[o + 2])) << 8 |
         uint32_t(uint8_t(b[o + 3]));
}
uint32_t Be16(const std::string& b, size_t o) { return uint32_t(uint8_t(b[o])) << 8 | uint32_t(uint8_t(b[o + 1])); }
uint32_t Le16(const std::string& b, size_t o) { return uint32_t(uint8_t(b[o])) | uint32_t(uint8_t(b[o + 1])) << 8; }
uint32_t Le24(const std::string& b, size_t o) { return Le16(b, o) | uint32_t(uint8_t(b[o + 2])) << 16; }
uint32_t Le32(const std::string& b, size_t o) { return Le16(b, o) | Le16(b, o + 2) << 16; }

ImageHeader Checked(const char* format, int64_t w, int64_t h, const std::string& source) {
  if (w <= 0 || h <= 0)
    throw std::runtime_error(source + ": corrupt " + format + " header (declares " + std::to_string(w) + "x" +
                             std::to_string(h) + " pixels)");
  return {format, w, h};
}

std::optional<ImageHeader> Jpeg(const std::string& b, const std::string& src) {
  size_t p = 2;
  while (p + 4 <= b.size()) {
    if (uint8_t(b[p]) != 0xFF) {
      // Bytes between segments: libjpeg skips them to the next 0xFF (a "corrupt data"
      // warning) and decodes on, so we do too. Giving up here let a 1.5 KB file found by
      // fuzz_image declare 12096 x 14895 pixels past both checks (a 540 MB decode).
      ++p;
      continue;
    }
    const uint8_t m = uint8_t(b[p + 1]);
    if (m == 0xFF) {  // fill byte
      ++p;
      continue;
    }
    if (m == 0xD8 || m == 0x01 || (m >= 0xD0 && m <= 0xD7)) {  // no length
      p += 2;
      continue;
    }
    const uint32_t len = Be16(b, p + 2);
    if (len < 2) throw std::runtime_error(src + ": corrupt jpeg header (segment length " + std::to_string(len) + ")");
    const bool sof = m >= 0xC0 && m <= 0xCF && m != 0xC4 && m != 0xC8 && m != 0xCC;
    if (sof) {
      if (p + 9 > b.size()) return std::nullopt;
      return Checked("jpeg", Be16(b, p + 7), Be16(b, p + 5), src);
    }
    if (m == 0xDA || m == 0xD9) return std::nullopt;  // scan data before any frame header
    p += 2 + len;
  }
  return std::nullopt;
}

std::optional<ImageHeader> Pnm(const std::string& b, const std::string& src) {
  // "P6 <ws> width <ws> height ..." with '#' comments.
  size_t p = 2;
  int64_t v[2] = {0, 0};
  for (int k = 0; k < 2; ++k) {
    while (p < b.size() && (std::isspace(uint8_t(b[p])) || b[p] == '#')) {
      if (b[p] == '#')
        while (p < b.size() && b[p] != '\n') ++p;
      else
        ++p;
    }
    if (p >= b.size() || !std::isdigit(uint8_t(b[p]))) return std::nullopt;
    int digits = 0;
    while (p < b.size() && std::isdigit(uint8_t(b[p]))) {
      if (++digits > 12) throw std::runtime_error(src + ": corrupt pnm header (size with more than 12 digits)");
      v[k] = v[k] * 10 + (b[p++] - '0');
    }
  }
  return Checked("pnm", v[0], v[1], src);
}

}  // namespace

std::optional<ImageHeader> ReadImageHeader(const std::string& b, const std::string& src) {
  if (b.size() >= 24 && std::memcmp(b.data(), "\x89PNG\r\n\x1a\n", 8) == 0) {
    if (std::memcmp(b.data() + 12, "IHDR", 4) != 0) throw std::runtime_error(src + ": corrupt png header (no IHDR)");
    return Checked("png", Be32(b, 16), Be32(b, 20), src);
  }
  if (b.size() >= 4 && uint8_t(b[0]) == 0xFF && uint8_t(b[1]) == 0xD8) return Jpeg(b, src);
  if (b.size() >= 26 && b[0] == 'B' && b[1] == 'M') {
    const uint32_t dib = Le32(b, 14);
    if (dib == 12) return Checked("bmp", Le16(b, 18), Le16(b, 20), src);
    const int64_t h = int32_t(Le32(b, 22));  // negative = top-down
    return Checked("bmp", int32_t(Le32(b, 18)), h < 0 ? -h : h, src);
  }
  if (b.size() >= 10 && (std::memcmp(b.data(), "GIF87a", 6) == 0 || std::memcmp(b.data(), "GIF89a", 6) == 0))
    return Checked("gif", Le16(b, 6), Le16(b, 8), src);
  if (b.size() >= 30 && std::memcmp(b.data(), "RIFF", 4) == 0 && std::memcmp(b.data() + 8, "WEBP", 4) == 0) {
    if (std::memcmp(b.data() + 12, "VP8 ", 4) == 0)
      return Checked("webp", Le16(b, 26) & 0x3FFF, Le16(b, 28) & 0x3FFF, src);
    if (std::memcmp(b.data() + 12, "VP8L", 4) == 0) {
      const uint32_t bits = Le32(b, 21);
      return Checked("webp", (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1, src);
    }
    if (std::memcmp(b.data() + 12, "VP8X", 4) == 0) return Checked("webp", Le24(b, 24) + 1, Le24(b, 27) + 1, src);
    return std::nullopt;
  }
  if (b.size() >= 3 && b[0] == 'P' && b[1] >= '1' && b[1] <= '6' && std::isspace(uint8_t(b[2]))) return Pnm(b, src);
  return std::nullopt;
}

}  // namespace dedode::io
