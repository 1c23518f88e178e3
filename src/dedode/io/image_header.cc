#include "dedode/io/image_header.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <stdexcept>

namespace dedode::io {
namespace {

// A header field lies past the end of the file (or past what we are willing to read).
struct CutOff {};

constexpr uint64_t kBlock = 1 << 16;
constexpr uint64_t kMaxRead = 16ull << 20;  // bytes read from a file in all

// Random access to a file's bytes: the whole contents in memory, or a file read lazily in
// blocks. Every accessor throws CutOff past the end.
class Bytes {
 public:
  explicit Bytes(const std::string& whole) : whole_(&whole), size_(whole.size()) {}
  Bytes(std::ifstream& file, uint64_t size) : file_(&file), size_(size) {}

  uint64_t size() const { return size_; }
  bool Has(uint64_t offset, uint64_t n) const { return offset <= size_ && n <= size_ - offset; }

  uint8_t U8(uint64_t o) {
    if (o >= size_) throw CutOff{};
    if (whole_) return uint8_t((*whole_)[size_t(o)]);
    const uint64_t start = o / kBlock * kBlock;
    if (start != cached_start_ || cached_ == nullptr) {
      auto it = blocks_.find(start);
      if (it == blocks_.end()) {
        if (read_ + kBlock > kMaxRead) throw CutOff{};
        std::string b(size_t(std::min(kBlock, size_ - start)), '\0');
        file_->clear();
        file_->seekg(std::streamoff(start));
        file_->read(b.data(), std::streamsize(b.size()));
        if (file_->gcount() != std::streamsize(b.size())) throw CutOff{};  // the file shrank
        read_ += kBlock;
        it = blocks_.emplace(start, std::move(b)).first;
      }
      cached_start_ = start;
      cached_ = &it->second;
    }
    return uint8_t((*cached_)[size_t(o - start)]);
  }
  bool Equals(uint64_t o, const char* s) { return Equals(o, s, std::strlen(s)); }
  bool Equals(uint64_t o, const char* s, size_t n) {
    if (!Has(o, n)) return false;
    for (size_t i = 0; i < n; ++i)
      if (U8(o + i) != uint8_t(s[i])) return false;
    return true;
  }
  uint32_t Be16(uint64_t o) { return uint32_t(U8(o)) << 8 | U8(o + 1); }
  uint32_t Be32(uint64_t o) { return Be16(o) << 16 | Be16(o + 2); }
  uint64_t Be64(uint64_t o) { return uint64_t(Be32(o)) << 32 | Be32(o + 4); }
  uint32_t Le16(uint64_t o) { return uint32_t(U8(o)) | uint32_t(U8(o + 1)) << 8; }
  uint32_t Le24(uint64_t o) { return Le16(o) | uint32_t(U8(o + 2)) << 16; }
  uint32_t Le32(uint64_t o) { return Le16(o) | Le16(o + 2) << 16; }
  uint64_t Le64(uint64_t o) { return uint64_t(Le32(o)) | uint64_t(Le32(o + 4)) << 32; }

 private:
  const std::string* whole_ = nullptr;
  std::ifstream* file_ = nullptr;
  uint64_t size_ = 0;
  std::map<uint64_t, std::string> blocks_;
  uint64_t cached_start_ = 0;
  const std::string* cached_ = nullptr;
  uint64_t read_ = 0;
};

[[noreturn]] void Corrupt(const std::string& src, const char* format, const std::string& what) {
  throw std::runtime_error(src + ": corrupt " + format + " header (" + what + ")");
}

ImageHeader Checked(const char* format, int64_t w, int64_t h, const std::string& source) {
  if (w <= 0 || h <= 0) Corrupt(source, format, "declares " + std::to_string(w) + "x" + std::to_string(h) + " pixels");
  return {format, w, h};
}

// More than 4 channels: nothing downstream reads them, and some decoders allocate per channel.
void CheckChannels(const char* format, int64_t channels, const std::string& src) {
  if (channels < 1 || channels > 4)
    Corrupt(src, format, std::to_string(channels) + " channels declared, dedode reads 1 to 4");
}

ImageHeader Jpeg(Bytes& b, const std::string& src) {
  uint64_t p = 2;
  while (true) {
    if (b.U8(p) != 0xFF) {
      // Bytes between segments: libjpeg skips them to the next 0xFF (a "corrupt data"
      // warning) and decodes on, so we do too. Giving up here let a 1.5 KB file found by
      // fuzz_image declare 12096 x 14895 pixels past both checks (a 540 MB decode).
      ++p;
      continue;
    }
    const uint8_t m = b.U8(p + 1);
    if (m == 0xFF) {  // fill byte
      ++p;
      continue;
    }
    if (m == 0x00 || m == 0xD8 || m == 0x01 || (m >= 0xD0 && m <= 0xD7)) {  // no length (00: stuffing)
      p += 2;
      continue;
    }
    const uint32_t len = b.Be16(p + 2);
    if (len < 2) Corrupt(src, "jpeg", "segment length " + std::to_string(len));
    const bool sof = m >= 0xC0 && m <= 0xCF && m != 0xC4 && m != 0xC8 && m != 0xCC;
    if (sof) return Checked("jpeg", b.Be16(p + 7), b.Be16(p + 5), src);
    if (m == 0xDA || m == 0xD9) Corrupt(src, "jpeg", "scan data or end of image before any frame header");
    p += 2 + len;
  }
}

// One number of a PNM header as OpenCV's PxM reader takes it (grfmt_pxm.cpp ReadNumber):
// white space and '#' comments (ended by '\n' or '\r') before it, and the byte that ends
// it is consumed, so "64#1" is 64 and then 1.
int64_t PnmNumber(Bytes& b, uint64_t& p, const std::string& src) {
  uint8_t c = b.U8(p++);
  while (!std::isdigit(c)) {
    if (c == '#') {
      do c = b.U8(p++);
      while (c != '\n' && c != '\r');
      c = b.U8(p++);
    } else if (std::isspace(c)) {
      while (std::isspace(c)) c = b.U8(p++);
    } else {
      Corrupt(src, "pnm", "unexpected byte " + std::to_string(int(c)) + " before a number");
    }
  }
  int64_t v = 0;
  do {
    v = v * 10 + (c - '0');
    if (v > 0x7FFFFFFF) Corrupt(src, "pnm", "a number above 2^31");
    c = b.U8(p++);
  } while (std::isdigit(c));
  return v;
}

ImageHeader Pnm(Bytes& b, const std::string& src) {  // "P6 <ws> width <ws> height ..."
  uint64_t p = 2;
  const int64_t w = PnmNumber(b, p, src);
  const int64_t h = PnmNumber(b, p, src);
  return Checked("pnm", w, h, src);
}

// PAM as OpenCV's reader takes it (grfmt_pam.cpp): "P7" and a line end, then lines
// "KEY value" (KEY of at most 8 characters; lines end at '\n' or '\r'; '#' comments;
// each key once) up to ENDHDR. Anything else fails OpenCV's decode too: refused here.
ImageHeader Pam(Bytes& b, const std::string& src) {
  if (b.U8(2) != '\n' && b.U8(2) != '\r') Corrupt(src, "pam", "no line end after P7");
  uint64_t p = 3;
  int64_t w = -1, h = -1, depth = -1;
  bool maxval = false;
  auto eol = [](uint8_t c) { return c == '\n' || c == '\r'; };
  for (int lines = 0;; ++lines) {
    if (lines > 256) Corrupt(src, "pam", "no ENDHDR within 256 lines");
    uint8_t c = b.U8(p++);
    while (std::isspace(c)) c = b.U8(p++);
    if (c == '#') {
      while (!eol(b.U8(p++))) {
      }
      continue;
    }
    std::string key;
    while (!std::isspace(c)) {
      if (key.size() == 8) Corrupt(src, "pam", "a header key longer than 8 characters");
      key += char(c);
      c = b.U8(p++);
    }
    std::string value;
    if (!eol(c)) {
      do c = b.U8(p++);
      while (std::isspace(c));
      while (!eol(c)) {
        if (value.size() == 255) Corrupt(src, "pam", "a header value longer than 255 characters");
        value += char(c);
        c = b.U8(p++);
      }
      while (!value.empty() && std::isspace(uint8_t(value.back()))) value.pop_back();
    }
    if (key == "ENDHDR") break;
    int64_t* field = key == "WIDTH" ? &w : key == "HEIGHT" ? &h : key == "DEPTH" ? &depth : nullptr;
    if (key == "MAXVAL") {
      if (maxval) Corrupt(src, "pam", "MAXVAL twice");
      maxval = true;
    } else if (field) {
      if (*field != -1) Corrupt(src, "pam", key + " twice");
      // OpenCV's ParseInt: an optional '-', digits, nothing after; empty reads as 0.
      size_t q = value.size() > 0 && value[0] == '-' ? 1 : 0;
      int64_t v = 0;
      for (; q < value.size() && std::isdigit(uint8_t(value[q])); ++q) {
        v = v * 10 + (value[q] - '0');
        if (v >= 0x7FFFFFFF) Corrupt(src, "pam", key + " above 2^31");
      }
      if (q < value.size()) Corrupt(src, "pam", key + " is not a number");
      *field = value.size() > 0 && value[0] == '-' ? -v : v;
    } else if (key != "TUPLTYPE") {
      Corrupt(src, "pam", "unknown header key '" + key + "'");
    }
  }
  if (w == -1 || h == -1 || depth == -1 || !maxval) Corrupt(src, "pam", "WIDTH, HEIGHT, DEPTH or MAXVAL missing");
  CheckChannels("pam", depth, src);
  return Checked("pam", w, h, src);
}

// A VP8 key frame / VP8L stream at `o` (libwebp's VP8GetInfo / VP8LGetInfo signatures).
std::optional<ImageHeader> Vp8(Bytes& b, uint64_t o, const std::string& src) {
  if (b.Has(o, 10) && b.U8(o + 3) == 0x9D && b.U8(o + 4) == 0x01 && b.U8(o + 5) == 0x2A)
    return Checked("webp", b.Le16(o + 6) & 0x3FFF, b.Le16(o + 8) & 0x3FFF, src);
  return std::nullopt;
}
std::optional<ImageHeader> Vp8l(Bytes& b, uint64_t o, const std::string& src) {
  if (b.Has(o, 5) && b.U8(o) == 0x2F && (b.U8(o + 4) >> 5) == 0) {
    const uint32_t bits = b.Le32(o + 1);
    return Checked("webp", (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1, src);
  }
  return std::nullopt;
}

// What libwebp's WebPGetFeatures accepts (OpenCV's WebP signature test): a RIFF container,
// or none; then a VP8X chunk (the canvas), or a "VP8 " / "VP8L" chunk whose tag decides the
// codec, or a bare stream, which libwebp tests for VP8L first.
std::optional<ImageHeader> WebP(Bytes& b, const std::string& src) {
  const bool riff = b.Equals(0, "RIFF") && b.Equals(8, "WEBP");
  const uint64_t c = riff ? 12 : 0;  // first chunk
  if (b.Equals(c, "VP8X")) return Checked("webp", int64_t(b.Le24(c + 12)) + 1, int64_t(b.Le24(c + 15)) + 1, src);
  if (b.Equals(c, "VP8 ")) {
    if (auto h = Vp8(b, c + 8, src)) return h;
    Corrupt(src, "webp", "no VP8 frame header in the VP8 chunk");
  }
  if (b.Equals(c, "VP8L")) {
    if (auto h = Vp8l(b, c + 8, src)) return h;
    Corrupt(src, "webp", "no VP8L header in the VP8L chunk");
  }
  if (riff) Corrupt(src, "webp", "unknown first chunk");
  if (auto h = Vp8l(b, 0, src)) return h;
  return Vp8(b, 0, src);
}

// The first directory, as libtiff reads it for OpenCV: the first copy of a repeated tag
// counts. OpenCV's TIFF decoder allocates one tile (TileWidth x TileLength) or one strip
// (ImageWidth x RowsPerStrip) as its work buffer, so that area is bounded as well.
ImageHeader Tiff(Bytes& b, const std::string& src) {
  const bool le = b.U8(0) == 'I';
  auto u16 = [&](uint64_t o) { return le ? b.Le16(o) : b.Be16(o); };
  auto u32 = [&](uint64_t o) { return le ? b.Le32(o) : b.Be32(o); };
  auto u64 = [&](uint64_t o) { return le ? b.Le64(o) : b.Be64(o); };
  const bool big = u16(2) == 43;
  if (big && (u16(4) != 8 || u16(6) != 0)) Corrupt(src, "tiff", "BigTIFF offset size is not 8");
  const uint64_t ifd = big ? u64(8) : u32(4);
  const uint64_t count = big ? u64(ifd) : u16(ifd);
  if (count == 0 || count > 4096) Corrupt(src, "tiff", std::to_string(count) + " directory entries");
  const uint64_t entry_size = big ? 20 : 12, first = ifd + (big ? 8 : 2);
  // ImageWidth, ImageLength, SamplesPerPixel, RowsPerStrip, TileWidth, TileLength.
  const uint32_t tags[] = {256, 257, 277, 278, 322, 323};
  int64_t v[6] = {-1, -1, -1, -1, -1, -1};
  for (uint64_t k = 0; k < count; ++k) {
    const uint64_t e = first + k * entry_size;
    const uint32_t tag = u16(e), type = u16(e + 2);
    int t = 0;
    while (t < 6 && tags[t] != tag) ++t;
    if (t == 6 || v[t] != -1) continue;  // another tag, or a repeat (libtiff ignores those)
    const uint64_t n = big ? u64(e + 4) : u32(e + 4);
    const uint64_t value = e + (big ? 12 : 8);
    if (n != 1) Corrupt(src, "tiff", "tag " + std::to_string(tag) + " with " + std::to_string(n) + " values");
    switch (type) {
      case 1: v[t] = b.U8(value); break;                            // BYTE
      case 6: v[t] = int8_t(b.U8(value)); break;                    // SBYTE
      case 3: v[t] = u16(value); break;                             // SHORT
      case 8: v[t] = int16_t(uint16_t(u16(value))); break;          // SSHORT
      case 4: v[t] = u32(value); break;                             // LONG
      case 9: v[t] = int32_t(u32(value)); break;                    // SLONG
      case 16:                                                      // LONG8, SLONG8 (BigTIFF)
      case 17:
        if (!big) Corrupt(src, "tiff", "an 8-byte value in a classic TIFF");
        v[t] = int64_t(std::min<uint64_t>(u64(value), uint64_t(1) << 62));
        break;
      default:
        Corrupt(src, "tiff", "tag " + std::to_string(tag) + " of type " + std::to_string(type));
    }
    if (v[t] < 0) Corrupt(src, "tiff", "tag " + std::to_string(tag) + " is negative");
  }
  const int64_t w = v[0], h = v[1];
  if (w < 0 || h < 0) Corrupt(src, "tiff", "no ImageWidth / ImageLength in the first directory");
  CheckChannels("tiff", v[2] < 0 ? 1 : v[2], src);
  ImageHeader r = Checked("tiff", w, h, src);
  // OpenCV: a missing or zero size is the image's; RowsPerStrip 2^32 - 1 means one strip.
  const bool tiled = v[4] >= 0 || v[5] >= 0;
  const int64_t tw = tiled && v[4] > 0 ? v[4] : w;
  const int64_t th = tiled ? (v[5] > 0 ? v[5] : h) : (v[3] > 0 && v[3] != 0xFFFFFFFFll ? v[3] : h);
  r.work_pixels = double(tw) * double(th);
  return r;
}

// J2K codestream at `o`: SOC, then SIZ with the reference grid, the tile grid and the
// component count. OpenJPEG allocates its per-tile structures for every declared tile at
// once (a 1x1-pixel tile grid over 255 x 257 pixels is 373 MB for an 81-byte file), so
// more tiles than a file of this size can carry (14 bytes of tile-part header each, past
// the first 4096) are refused.
ImageHeader J2k(Bytes& b, uint64_t o, const std::string& src) {
  if (b.Be16(o) != 0xFF4F || b.Be16(o + 2) != 0xFF51) Corrupt(src, "jpeg 2000", "no SIZ marker after SOC");
  const int64_t x = b.Be32(o + 8), y = b.Be32(o + 12), x0 = b.Be32(o + 16), y0 = b.Be32(o + 20);
  const int64_t tw = b.Be32(o + 24), th = b.Be32(o + 28), tx0 = b.Be32(o + 32), ty0 = b.Be32(o + 36);
  CheckChannels("jpeg 2000", b.Be16(o + 40), src);
  ImageHeader r = Checked("jpeg 2000", x - x0, y - y0, src);
  if (tw == 0 || th == 0 || tx0 > x0 || ty0 > y0) Corrupt(src, "jpeg 2000", "bad tile grid");
  const double tiles = std::ceil(double(x - tx0) / double(tw)) * std::ceil(double(y - ty0) / double(th));
  if (tiles > 4096.0 + double(b.size()) / 14.0)
    Corrupt(src, "jpeg 2000", std::to_string(int64_t(std::min(tiles, 1e18))) + " tiles declared in a file of " +
                                  std::to_string(b.size()) + " bytes");
  return r;
}

ImageHeader Jp2(Bytes& b, const std::string& src) {
  uint64_t p = 0;
  for (int boxes = 0; boxes < 1024; ++boxes) {
    uint64_t len = b.Be32(p), header = 8;
    const bool codestream = b.Equals(p + 4, "jp2c");
    if (len == 1) {
      len = b.Be64(p + 8);
      header = 16;
    } else if (len == 0) {
      len = b.size() - p;  // the last box
    }
    if (codestream) return J2k(b, p + header, src);
    if (len < header || !b.Has(p, len)) Corrupt(src, "jpeg 2000", "box length " + std::to_string(len));
    p += len;
  }
  Corrupt(src, "jpeg 2000", "no codestream box within 1024 boxes");
}

[[noreturn]] void Refuse(const std::string& src, const std::string& what) {
  throw std::runtime_error(src + ": " + what + " files are not supported (dedode reads " + kReadableImageFormats +
                           " with 8- or 16-bit pixels); convert it first");
}

std::optional<ImageHeader> Dispatch(Bytes& b, const std::string& src) {
  // OpenCV 4.6's decoder order (imgcodecs/src/loadsave.cpp), with each one's signature test.
  if (b.Equals(0, "BM")) {
    const uint32_t dib = b.Le32(14);
    if (dib == 12) return Checked("bmp", b.Le16(18), b.Le16(20), src);
    const int64_t h = int32_t(b.Le32(22));  // negative = top-down
    return Checked("bmp", int32_t(b.Le32(18)), h < 0 ? -h : h, src);
  }
  if (b.Equals(0, "#?RGBE") || b.Equals(0, "#?RADIANCE")) Refuse(src, "Radiance HDR (floating-point)");
  if (b.Equals(0, "\xFF\xD8\xFF")) return Jpeg(b, src);
  // Before WebP: our WebP test is looser than libwebp's, and refusing is always safe.
  if (b.Equals(128, "DICM")) Refuse(src, "DICOM");
  if (auto h = WebP(b, src)) return h;
  if (b.Equals(0, "\x59\xA6\x6A\x95"))
    return Checked("sun raster", int32_t(b.Be32(4)), int32_t(b.Be32(8)), src);
  if (b.Has(0, 3) && b.U8(0) == 'P' && std::isspace(b.U8(2))) {
    const uint8_t k = b.U8(1);
    if (k >= '1' && k <= '6') return Pnm(b, src);
    if (k == '7') return Pam(b, src);
    if (k == 'F' || k == 'f') Refuse(src, "PFM (floating-point)");
  }
  // Classic TIFF and BigTIFF, in either byte order.
  if (b.Equals(0, "II\x2A\x00", 4) || b.Equals(0, "MM\x00\x2A", 4) || b.Equals(0, "II\x2B\x00", 4) ||
      b.Equals(0, "MM\x00\x2B", 4))
    return Tiff(b, src);
  if (b.Equals(0, "\x89PNG\r\n\x1a\n")) {
    if (!b.Equals(12, "IHDR")) Corrupt(src, "png", "no IHDR");
    return Checked("png", b.Be32(16), b.Be32(20), src);
  }
  if (b.Equals(0, "\x00\x00\x00\x0cjP  \r\n\x87\n", 12)) return Jp2(b, src);
  if (b.Equals(0, "\xFF\x4F\xFF\x51")) return J2k(b, 0, src);
  if (b.Equals(0, "\x76\x2F\x31\x01")) Refuse(src, "OpenEXR (floating-point)");
  if (b.Equals(0, "NITF") || b.Equals(140, "DTED")) Refuse(src, "NITF / DTED (GDAL)");
  if (b.Equals(0, "GIF87a") || b.Equals(0, "GIF89a")) return Checked("gif", b.Le16(6), b.Le16(8), src);
  return std::nullopt;
}

std::optional<ImageHeader> Read(Bytes& b, const std::string& src) {
  try {
    return Dispatch(b, src);
  } catch (const CutOff&) {
    throw std::runtime_error(src + ": image header cut off (a truncated file, or no size within the first " +
                             std::to_string(kMaxRead >> 20) + " MiB)");
  }
}

}  // namespace

std::optional<ImageHeader> ReadImageHeader(const std::string& bytes, const std::string& source) {
  Bytes b(bytes);
  return Read(b, source);
}

std::optional<ImageHeader> ReadImageHeaderFromFile(const std::string& path, int64_t file_size) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw std::runtime_error(path + ": image file not readable");
  Bytes b(f, uint64_t(std::max<int64_t>(file_size, 0)));
  return Read(b, path);
}

}  // namespace dedode::io
