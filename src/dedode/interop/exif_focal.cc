#include "dedode/interop/exif_focal.h"

#include <algorithm>
#include <fstream>
#include <vector>

namespace dedode::interop {
namespace {

// A little- or big-endian view of the TIFF block; reads outside it return false.
class Tiff {
 public:
  Tiff(const unsigned char* p, size_t n) : p_(p), n_(n) {}
  bool Init() {
    if (n_ < 8) return false;
    if (p_[0] == 'I' && p_[1] == 'I')
      le_ = true;
    else if (p_[0] == 'M' && p_[1] == 'M')
      le_ = false;
    else
      return false;
    uint32_t magic = 0;
    return U16(2, &magic) && magic == 42;
  }
  bool U16(size_t off, uint32_t* v) const {
    if (off > n_ || n_ - off < 2) return false;
    *v = le_ ? uint32_t(p_[off]) | uint32_t(p_[off + 1]) << 8 : uint32_t(p_[off]) << 8 | uint32_t(p_[off + 1]);
    return true;
  }
  bool U32(size_t off, uint32_t* v) const {
    if (off > n_ || n_ - off < 4) return false;
    uint32_t a = 0, b = 0;
    U16(off, &a);
    U16(off + 2, &b);
    *v = le_ ? (a | b << 16) : (a << 16 | b);
    return true;
  }
  size_t size() const { return n_; }

 private:
  const unsigned char* p_;
  size_t n_;
  bool le_ = true;
};

struct Entry {
  uint32_t tag = 0, type = 0, count = 0, value_offset = 0;  // value_offset: offset of the value bytes
};

// Entries of the IFD at `off` (at most 512, as no real IFD has more).
bool ReadIfd(const Tiff& t, uint32_t off, std::vector<Entry>* out) {
  uint32_t n = 0;
  if (!t.U16(off, &n) || n > 512) return false;
  for (uint32_t i = 0; i < n; ++i) {
    const size_t e = size_t(off) + 2 + 12 * size_t(i);
    Entry en;
    if (!t.U16(e, &en.tag) || !t.U16(e + 2, &en.type) || !t.U32(e + 4, &en.count)) return false;
    const size_t unit = en.type == 3 ? 2 : (en.type == 4 ? 4 : (en.type == 5 ? 8 : 1));
    const uint64_t bytes = uint64_t(unit) * en.count;
    if (bytes <= 4) {
      en.value_offset = static_cast<uint32_t>(e + 8);
    } else if (!t.U32(e + 8, &en.value_offset) || en.value_offset > t.size() || bytes > t.size() - en.value_offset) {
      continue;  // value outside the block: ignore this entry
    }
    out->push_back(en);
  }
  return true;
}

// An unsigned SHORT / LONG or a RATIONAL entry as a number.
bool Number(const Tiff& t, const Entry& e, double* v) {
  if (e.count < 1) return false;
  uint32_t a = 0, b = 0;
  switch (e.type) {
    case 3:
      if (!t.U16(e.value_offset, &a)) return false;
      *v = a;
      return true;
    case 4:
      if (!t.U32(e.value_offset, &a)) return false;
      *v = a;
      return true;
    case 5:
      if (!t.U32(e.value_offset, &a) || !t.U32(e.value_offset + 4, &b) || b == 0) return false;
      *v = double(a) / double(b);
      return true;
    default:
      return false;
  }
}

}  // namespace

std::optional<ExifFocal> ParseExifFocal(const std::string& bytes) {
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  const size_t n = bytes.size();
  if (n < 4 || p[0] != 0xFF || p[1] != 0xD8) return std::nullopt;
  size_t pos = 2;
  while (pos + 4 <= n) {
    if (p[pos] != 0xFF) return std::nullopt;
    const unsigned marker = p[pos + 1];
    if (marker == 0xD8 || marker == 0x01 || (marker >= 0xD0 && marker <= 0xD7)) {  // no length
      pos += 2;
      continue;
    }
    if (marker == 0xDA || marker == 0xD9) return std::nullopt;  // image data: no EXIF before it
    const size_t len = size_t(p[pos + 2]) << 8 | p[pos + 3];
    if (len < 2 || pos + 2 + len > n) return std::nullopt;
    const unsigned char* seg = p + pos + 4;
    const size_t seg_len = len - 2;
    if (marker == 0xE1 && seg_len >= 14 && std::equal(seg, seg + 6, "Exif\0\0")) {
      Tiff t(seg + 6, seg_len - 6);
      if (!t.Init()) return std::nullopt;
      uint32_t ifd0 = 0;
      std::vector<Entry> e0, ex;
      if (!t.U32(4, &ifd0) || !ReadIfd(t, ifd0, &e0)) return std::nullopt;
      uint32_t exif_ifd = 0;
      for (const Entry& e : e0)
        if (e.tag == 0x8769 && e.type == 4) t.U32(e.value_offset, &exif_ifd);
      if (exif_ifd == 0 || exif_ifd == ifd0 || !ReadIfd(t, exif_ifd, &ex)) return std::nullopt;
      ExifFocal f;
      for (const Entry& e : ex) {
        double v = 0;
        if (!Number(t, e, &v)) continue;
        if (e.tag == 0x920A) f.focal_mm = v;
        if (e.tag == 0xA405) f.focal_35mm = v;
        if (e.tag == 0xA20E) f.plane_x_resolution = v;
        if (e.tag == 0xA210) f.plane_resolution_unit = static_cast<int>(v);
        if (e.tag == 0xA002) f.pixel_x = static_cast<int64_t>(v);
        if (e.tag == 0xA003) f.pixel_y = static_cast<int64_t>(v);
      }
      return f;
    }
    pos += 2 + len;
  }
  return std::nullopt;
}

std::optional<ExifFocal> ReadExifFocal(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return std::nullopt;
  std::string bytes(size_t(1) << 20, '\0');
  in.read(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  bytes.resize(static_cast<size_t>(in.gcount()));
  return ParseExifFocal(bytes);
}

std::optional<double> FocalLengthPixels(const ExifFocal& x, int64_t width, int64_t height) {
  const double max_size = static_cast<double>(std::max(width, height));
  if (max_size <= 0) return std::nullopt;
  if (x.focal_35mm > 0 && x.focal_35mm < 10000) return x.focal_35mm / 36.0 * max_size;
  double unit_mm = 0;
  switch (x.plane_resolution_unit) {
    case 2:
      unit_mm = 25.4;
      break;
    case 3:
      unit_mm = 10;
      break;
    case 4:
      unit_mm = 1;
      break;
    case 5:
      unit_mm = 0.001;
      break;
    default:
      return std::nullopt;
  }
  if (!(x.focal_mm > 0 && x.focal_mm < 10000 && x.plane_x_resolution > 0)) return std::nullopt;
  const double sensor_max = static_cast<double>(std::max(x.pixel_x, x.pixel_y));
  const double scale = sensor_max > 0 ? max_size / sensor_max : 1.0;
  const double f = x.focal_mm * x.plane_x_resolution / unit_mm * scale;
  if (!(f > 0 && f < 1e7)) return std::nullopt;
  return f;
}

}  // namespace dedode::interop
