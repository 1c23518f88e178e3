#include "dedode/io/colmap_model.h"

#include <charconv>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string_view>

#include "dedode/util/atomic_file.h"

namespace dedode::io {
namespace {

namespace fs = std::filesystem;

// COLMAP's camera models (src/colmap/sensor/models.h), id order.
constexpr ColmapCameraModelInfo kModels[] = {
    {0, "SIMPLE_PINHOLE", 3},
    {1, "PINHOLE", 4},
    {2, "SIMPLE_RADIAL", 4},
    {3, "RADIAL", 5},
    {4, "OPENCV", 8},
    {5, "OPENCV_FISHEYE", 8},
    {6, "FULL_OPENCV", 12},
    {7, "FOV", 5},
    {8, "SIMPLE_RADIAL_FISHEYE", 4},
    {9, "RADIAL_FISHEYE", 5},
    {10, "THIN_PRISM_FISHEYE", 12},
    {11, "RAD_TAN_THIN_PRISM_FISHEYE", 16},
};

constexpr uint64_t kInvalidPoint3DId = std::numeric_limits<uint64_t>::max();  // COLMAP's "none"

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open file");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw std::runtime_error(path + ": read failed");
  return ss.str();
}

void WriteFile(const std::string& path, const std::string& bytes) { util::WriteFileAtomically(path, bytes); }

const ColmapCameraModelInfo& ModelForWrite(const ColmapCamera& c) {
  const ColmapCameraModelInfo* m = FindColmapCameraModel(c.model);
  if (!m)
    throw std::invalid_argument("camera " + std::to_string(c.id) + ": unknown COLMAP camera model '" + c.model + "'");
  if (int(c.params.size()) != m->num_params)
    throw std::invalid_argument("camera " + std::to_string(c.id) + ": model " + c.model + " takes " +
                                std::to_string(m->num_params) + " parameters, got " + std::to_string(c.params.size()));
  return *m;
}

template <typename Map>
void CheckKeys(const Map& map, const char* what) {
  for (const auto& [key, rec] : map)
    if (key != rec.id)
      throw std::invalid_argument(std::string("COLMAP model: ") + what + " map key " + std::to_string(key) +
                                  " holds a record with id " + std::to_string(rec.id));
}

void CheckModel(const ColmapModel& m) {
  CheckKeys(m.cameras, "camera");
  CheckKeys(m.images, "image");
  CheckKeys(m.points3D, "point3D");
  for (const auto& [id, c] : m.cameras) ModelForWrite(c);
  for (const auto& [id, p] : m.points3D)
    if (id < 0) throw std::invalid_argument("COLMAP model: negative point3D id " + std::to_string(id));
  for (const auto& [id, im] : m.images)
    for (const ColmapPoint2D& p : im.points2D)
      if (p.point3D_id < -1)
        throw std::invalid_argument("COLMAP model: image " + std::to_string(id) + " has point3D_id " +
                                    std::to_string(p.point3D_id) + " (expected -1 or >= 0)");
}

// ---------------------------------------------------------------------------------------
// Text format.

bool IsBlank(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\f' || c == '\v'; }

std::string_view Trim(std::string_view s) {
  while (!s.empty() && IsBlank(s.front())) s.remove_prefix(1);
  while (!s.empty() && IsBlank(s.back())) s.remove_suffix(1);
  return s;
}

// The blank-separated fields of one line, read in order without storing them (a
// hostile line costs no memory beyond the records it yields).
class Fields {
 public:
  explicit Fields(std::string_view line) : line_(line) {}
  // Fields left from the current position.
  size_t Count() const {
    Fields c = *this;
    size_t n = 0;
    while (!c.Take().empty()) ++n;
    return n;
  }
  // The next field, or "" at the end of the line.
  std::string_view Take() {
    while (pos_ < line_.size() && IsBlank(line_[pos_])) ++pos_;
    const size_t b = pos_;
    while (pos_ < line_.size() && !IsBlank(line_[pos_])) ++pos_;
    return line_.substr(b, pos_ - b);
  }
  // Everything after the current position, trimmed.
  std::string_view Rest() const { return Trim(line_.substr(pos_)); }

 private:
  std::string_view line_;
  size_t pos_ = 0;
};

// A text file split into lines; `where(k)` names line k (1-based) in errors.
class TextFile {
 public:
  explicit TextFile(const std::string& path) : path_(path), data_(ReadFile(path)) {
    size_t b = 0;
    while (b < data_.size()) {
      size_t e = data_.find('\n', b);
      if (e == std::string::npos) e = data_.size();
      lines_.emplace_back(data_.data() + b, e - b);
      b = e + 1;
    }
  }
  size_t size() const { return lines_.size(); }
  std::string_view line(size_t k) const { return lines_[k]; }
  std::string where(size_t k) const { return path_ + ":" + std::to_string(k + 1); }
  // A data line: not blank, not a comment.
  bool IsRecord(size_t k) const {
    const std::string_view t = Trim(lines_[k]);
    return !t.empty() && t.front() != '#';
  }

 private:
  std::string path_;
  std::string data_;
  std::vector<std::string_view> lines_;
};

[[noreturn]] void Bad(const std::string& where, const std::string& msg) {
  throw std::runtime_error(where + ": " + msg);
}

double ParseDouble(std::string_view t, const std::string& where, const char* what) {
  std::string_view s = t;
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  double v = 0;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  if (s.empty() || r.ec != std::errc() || r.ptr != s.data() + s.size())
    Bad(where, std::string("expected a number for ") + what + ", got '" + std::string(t) + "'");
  return v;
}

int64_t ParseInt(std::string_view t, const std::string& where, const char* what, int64_t lo, int64_t hi) {
  std::string_view s = t;
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  int64_t v = 0;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  if (s.empty() || r.ec != std::errc() || r.ptr != s.data() + s.size() || v < lo || v > hi)
    Bad(where, std::string("expected an integer in [") + std::to_string(lo) + ", " + std::to_string(hi) + "] for " +
                   what + ", got '" + std::string(t) + "'");
  return v;
}

constexpr int64_t kU32Max = std::numeric_limits<uint32_t>::max();
constexpr int64_t kI64Max = std::numeric_limits<int64_t>::max();

void ReadCamerasText(const std::string& path, ColmapModel* m) {
  const TextFile f(path);
  for (size_t k = 0; k < f.size(); ++k) {
    if (!f.IsRecord(k)) continue;
    const std::string w = f.where(k);
    Fields t(f.line(k));
    const size_t n = t.Count();
    if (n < 4) Bad(w, "expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[], got " + std::to_string(n) + " fields");
    ColmapCamera c;
    c.id = uint32_t(ParseInt(t.Take(), w, "CAMERA_ID", 0, kU32Max));
    c.model = std::string(t.Take());
    const ColmapCameraModelInfo* info = FindColmapCameraModel(c.model);
    if (!info) Bad(w, "unknown camera model '" + c.model + "'");
    c.width = ParseInt(t.Take(), w, "WIDTH", 0, kI64Max);
    c.height = ParseInt(t.Take(), w, "HEIGHT", 0, kI64Max);
    if (n - 4 != size_t(info->num_params))
      Bad(w, "camera " + std::to_string(c.id) + ": model " + c.model + " takes " + std::to_string(info->num_params) +
                 " parameters, got " + std::to_string(n - 4));
    for (size_t i = 4; i < n; ++i) c.params.push_back(ParseDouble(t.Take(), w, "PARAMS"));
    if (!m->cameras.emplace(c.id, c).second) Bad(w, "duplicate CAMERA_ID " + std::to_string(c.id));
  }
}

void ReadImagesText(const std::string& path, ColmapModel* m) {
  const TextFile f(path);
  for (size_t k = 0; k < f.size(); ++k) {
    if (!f.IsRecord(k)) continue;
    const std::string w = f.where(k);
    Fields t(f.line(k));
    const size_t n = t.Count();
    if (n < 10) Bad(w, "expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME, got " + std::to_string(n) + " fields");
    ColmapImage im;
    im.id = uint32_t(ParseInt(t.Take(), w, "IMAGE_ID", 0, kU32Max));
    for (int i = 0; i < 4; ++i) im.qvec[i] = ParseDouble(t.Take(), w, "QVEC");
    for (int i = 0; i < 3; ++i) im.tvec[i] = ParseDouble(t.Take(), w, "TVEC");
    im.camera_id = uint32_t(ParseInt(t.Take(), w, "CAMERA_ID", 0, kU32Max));
    im.name = std::string(t.Rest());  // the rest of the line (names may hold blanks)
    // The POINTS2D line always follows, possibly empty (or missing at the end of the file).
    if (k + 1 < f.size()) {
      ++k;
      const std::string wp = f.where(k);
      Fields p(f.line(k));
      const size_t np = p.Count();
      if (np % 3)
        Bad(wp, "image " + std::to_string(im.id) + ": POINTS2D needs triples (X Y POINT3D_ID), got " +
                    std::to_string(np) + " values");
      im.points2D.resize(np / 3);
      for (ColmapPoint2D& q : im.points2D) {
        q.x = ParseDouble(p.Take(), wp, "X");
        q.y = ParseDouble(p.Take(), wp, "Y");
        q.point3D_id = ParseInt(p.Take(), wp, "POINT3D_ID", -1, kI64Max);
      }
    }
    const uint32_t id = im.id;
    if (!m->images.emplace(id, std::move(im)).second) Bad(w, "duplicate IMAGE_ID " + std::to_string(id));
  }
}

void ReadPoints3DText(const std::string& path, ColmapModel* m) {
  const TextFile f(path);
  for (size_t k = 0; k < f.size(); ++k) {
    if (!f.IsRecord(k)) continue;
    const std::string w = f.where(k);
    Fields t(f.line(k));
    const size_t n = t.Count();
    if (n < 8 || (n - 8) % 2)
      Bad(w, "expected POINT3D_ID X Y Z R G B ERROR and (IMAGE_ID POINT2D_IDX) pairs, got " + std::to_string(n) +
                 " fields");
    ColmapPoint3D p;
    p.id = ParseInt(t.Take(), w, "POINT3D_ID", 0, kI64Max);
    for (int i = 0; i < 3; ++i) p.xyz[i] = ParseDouble(t.Take(), w, "XYZ");
    for (int i = 0; i < 3; ++i) p.rgb[i] = uchar(ParseInt(t.Take(), w, "RGB", 0, 255));
    p.error = ParseDouble(t.Take(), w, "ERROR");
    p.track.resize((n - 8) / 2);
    for (ColmapTrackElement& e : p.track) {
      e.image_id = uint32_t(ParseInt(t.Take(), w, "IMAGE_ID", 0, kU32Max));
      e.point2D_idx = uint32_t(ParseInt(t.Take(), w, "POINT2D_IDX", 0, kU32Max));
    }
    const int64_t id = p.id;
    if (!m->points3D.emplace(id, std::move(p)).second) Bad(w, "duplicate POINT3D_ID " + std::to_string(id));
  }
}

void AppendNumber(std::string& out, double v) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);  // shortest round-trip form
  out.append(buf, r.ptr);
}

std::string Mean(size_t total, size_t n) {
  std::string s;
  AppendNumber(s, n ? double(total) / double(n) : 0.0);
  return s;
}

// ---------------------------------------------------------------------------------------
// Binary format.

class ByteReader {
 public:
  explicit ByteReader(const std::string& path) : path_(path), data_(ReadFile(path)) {}
  size_t left() const { return data_.size() - pos_; }
  [[noreturn]] void Fail(const std::string& msg) const {
    throw std::runtime_error(path_ + ": " + msg + " (at byte " + std::to_string(pos_) + " of " +
                             std::to_string(data_.size()) + ")");
  }
  void Need(size_t n, const char* what) const {
    if (n > left())
      Fail(std::string("truncated: ") + what + " needs " + std::to_string(n) + " bytes, " + std::to_string(left()) +
           " left");
  }
  // A count of records of at least `min_bytes` each must fit in the bytes left.
  void CheckCount(uint64_t n, size_t min_bytes, const char* what) const {
    if (n > left() / min_bytes)
      Fail("declares " + std::to_string(n) + " " + what + " but only " + std::to_string(left()) +
           " bytes are left (each takes at least " + std::to_string(min_bytes) + ")");
  }
  uint64_t Uint(int bytes, const char* what) {
    Need(size_t(bytes), what);
    uint64_t v = 0;
    for (int k = 0; k < bytes; ++k) v |= uint64_t(static_cast<unsigned char>(data_[pos_ + size_t(k)])) << (8 * k);
    pos_ += size_t(bytes);
    return v;
  }
  uint8_t U8(const char* what) { return uint8_t(Uint(1, what)); }
  uint32_t U32(const char* what) { return uint32_t(Uint(4, what)); }
  int32_t I32(const char* what) { return int32_t(U32(what)); }
  uint64_t U64(const char* what) { return Uint(8, what); }
  double F64(const char* what) {
    const uint64_t bits = Uint(8, what);
    double v;
    std::memcpy(&v, &bits, 8);
    return v;
  }
  std::string CString(const char* what) {
    const size_t e = data_.find('\0', pos_);
    if (e == std::string::npos) Fail(std::string("truncated: ") + what + " has no terminating NUL byte");
    std::string s = data_.substr(pos_, e - pos_);
    pos_ = e + 1;
    return s;
  }
  void ExpectEnd() const {
    if (left()) Fail(std::to_string(left()) + " unexpected trailing bytes");
  }

 private:
  std::string path_;
  std::string data_;
  size_t pos_ = 0;
};

class ByteWriter {
 public:
  std::string out;
  void Uint(uint64_t v, int bytes) {
    for (int k = 0; k < bytes; ++k) out.push_back(char((v >> (8 * k)) & 0xFF));
  }
  void U8(uint8_t v) { Uint(v, 1); }
  void U32(uint32_t v) { Uint(v, 4); }
  void I32(int32_t v) { Uint(uint32_t(v), 4); }
  void U64(uint64_t v) { Uint(v, 8); }
  void F64(double d) {
    uint64_t bits;
    std::memcpy(&bits, &d, 8);
    Uint(bits, 8);
  }
};

int64_t CheckedI64(ByteReader& r, uint64_t v, const char* what) {
  if (v > uint64_t(kI64Max)) r.Fail(std::string(what) + " " + std::to_string(v) + " is out of range");
  return int64_t(v);
}

void ReadCamerasBinary(const std::string& path, ColmapModel* m) {
  ByteReader r(path);
  const uint64_t n = r.U64("the number of cameras");
  r.CheckCount(n, 4 + 4 + 8 + 8, "cameras");
  for (uint64_t k = 0; k < n; ++k) {
    ColmapCamera c;
    c.id = r.U32("camera_id");
    const int32_t model_id = r.I32("model_id");
    const ColmapCameraModelInfo* info = FindColmapCameraModel(model_id);
    if (!info)
      r.Fail("camera " + std::to_string(c.id) + ": unknown camera model id " + std::to_string(model_id) +
             " (expected 0.." + std::to_string(std::size(kModels) - 1) + ")");
    c.model = info->name;
    c.width = CheckedI64(r, r.U64("width"), "width");
    c.height = CheckedI64(r, r.U64("height"), "height");
    r.Need(size_t(info->num_params) * 8, "camera params");
    for (int i = 0; i < info->num_params; ++i) c.params.push_back(r.F64("camera params"));
    if (!m->cameras.emplace(c.id, c).second) r.Fail("duplicate camera_id " + std::to_string(c.id));
  }
  r.ExpectEnd();
}

void ReadImagesBinary(const std::string& path, ColmapModel* m) {
  ByteReader r(path);
  const uint64_t n = r.U64("the number of images");
  r.CheckCount(n, 4 + 32 + 24 + 4 + 1 + 8, "images");
  for (uint64_t k = 0; k < n; ++k) {
    ColmapImage im;
    im.id = r.U32("image_id");
    for (int i = 0; i < 4; ++i) im.qvec[i] = r.F64("qvec");
    for (int i = 0; i < 3; ++i) im.tvec[i] = r.F64("tvec");
    im.camera_id = r.U32("camera_id");
    im.name = r.CString("image name");
    const uint64_t np = r.U64("the number of points2D");
    r.CheckCount(np, 24, "points2D");
    im.points2D.resize(size_t(np));
    for (ColmapPoint2D& p : im.points2D) {
      p.x = r.F64("point2D x");
      p.y = r.F64("point2D y");
      const uint64_t id = r.U64("point3D_id");
      p.point3D_id = id == kInvalidPoint3DId ? -1 : CheckedI64(r, id, "point3D_id");
    }
    const uint32_t id = im.id;
    if (!m->images.emplace(id, std::move(im)).second) r.Fail("duplicate image_id " + std::to_string(id));
  }
  r.ExpectEnd();
}

void ReadPoints3DBinary(const std::string& path, ColmapModel* m) {
  ByteReader r(path);
  const uint64_t n = r.U64("the number of points3D");
  r.CheckCount(n, 8 + 24 + 3 + 8 + 8, "points3D");
  for (uint64_t k = 0; k < n; ++k) {
    ColmapPoint3D p;
    p.id = CheckedI64(r, r.U64("point3D_id"), "point3D_id");
    for (int i = 0; i < 3; ++i) p.xyz[i] = r.F64("xyz");
    for (int i = 0; i < 3; ++i) p.rgb[i] = r.U8("rgb");
    p.error = r.F64("error");
    const uint64_t nt = r.U64("the track length");
    r.CheckCount(nt, 8, "track elements");
    p.track.resize(size_t(nt));
    for (ColmapTrackElement& e : p.track) {
      e.image_id = r.U32("track image_id");
      e.point2D_idx = r.U32("track point2D_idx");
    }
    const int64_t id = p.id;
    if (!m->points3D.emplace(id, std::move(p)).second) r.Fail("duplicate point3D_id " + std::to_string(id));
  }
  r.ExpectEnd();
}

std::string Path(const std::string& dir, const char* file) { return (fs::path(dir) / file).string(); }

void RequireFiles(const std::string& dir, const char* const (&files)[3]) {
  for (const char* f : files)
    if (!fs::is_regular_file(Path(dir, f)))
      throw std::runtime_error(Path(dir, f) + ": missing (a COLMAP model needs cameras, images and points3D files)");
}

constexpr const char* kTextFiles[3] = {"cameras.txt", "images.txt", "points3D.txt"};
constexpr const char* kBinaryFiles[3] = {"cameras.bin", "images.bin", "points3D.bin"};

}  // namespace

const ColmapCameraModelInfo* FindColmapCameraModel(const std::string& name) {
  for (const auto& m : kModels)
    if (name == m.name) return &m;
  return nullptr;
}

const ColmapCameraModelInfo* FindColmapCameraModel(int id) {
  for (const auto& m : kModels)
    if (id == m.id) return &m;
  return nullptr;
}

ColmapModel ReadColmapModelText(const std::string& dir) {
  RequireFiles(dir, kTextFiles);
  ColmapModel m;
  ReadCamerasText(Path(dir, "cameras.txt"), &m);
  ReadImagesText(Path(dir, "images.txt"), &m);
  ReadPoints3DText(Path(dir, "points3D.txt"), &m);
  return m;
}

ColmapModel ReadColmapModelBinary(const std::string& dir) {
  RequireFiles(dir, kBinaryFiles);
  ColmapModel m;
  ReadCamerasBinary(Path(dir, "cameras.bin"), &m);
  ReadImagesBinary(Path(dir, "images.bin"), &m);
  ReadPoints3DBinary(Path(dir, "points3D.bin"), &m);
  return m;
}

ColmapModel ReadColmapModel(const std::string& dir) {
  if (!fs::is_directory(dir)) throw std::runtime_error(dir + ": not a directory (expected a COLMAP sparse model)");
  const auto any = [&](const char* const(&files)[3]) {
    for (const char* f : files)
      if (fs::exists(Path(dir, f))) return true;
    return false;
  };
  if (any(kBinaryFiles)) return ReadColmapModelBinary(dir);
  if (any(kTextFiles)) return ReadColmapModelText(dir);
  throw std::runtime_error(dir +
                           ": no COLMAP model (expected cameras.bin, images.bin, points3D.bin or "
                           "cameras.txt, images.txt, points3D.txt)");
}

void WriteColmapModelText(const ColmapModel& m, const std::string& dir) {
  CheckModel(m);
  for (const auto& [id, im] : m.images) {
    const std::string_view t = Trim(im.name);
    if (im.name.empty() || t.size() != im.name.size() || im.name.find_first_of("\r\n") != std::string::npos)
      throw std::invalid_argument("image " + std::to_string(id) + ": name '" + im.name +
                                  "' cannot be written to images.txt (empty, line break or leading/trailing blank)");
  }
  fs::create_directories(dir);
  std::string s;
  s += "# Camera list with one line of data per camera:\n";
  s += "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n";
  s += "# Number of cameras: " + std::to_string(m.cameras.size()) + "\n";
  for (const auto& [id, c] : m.cameras) {
    s += std::to_string(id) + " " + c.model + " " + std::to_string(c.width) + " " + std::to_string(c.height);
    for (double p : c.params) {
      s += ' ';
      AppendNumber(s, p);
    }
    s += '\n';
  }
  WriteFile(Path(dir, "cameras.txt"), s);

  size_t observations = 0;
  for (const auto& [id, im] : m.images)
    for (const ColmapPoint2D& p : im.points2D) observations += p.point3D_id >= 0;
  s.clear();
  s += "# Image list with two lines of data per image:\n";
  s += "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n";
  s += "#   POINTS2D[] as (X, Y, POINT3D_ID)\n";
  s += "# Number of images: " + std::to_string(m.images.size()) +
       ", mean observations per image: " + Mean(observations, m.images.size()) + "\n";
  for (const auto& [id, im] : m.images) {
    s += std::to_string(id);
    for (int i = 0; i < 4; ++i) {
      s += ' ';
      AppendNumber(s, im.qvec[i]);
    }
    for (int i = 0; i < 3; ++i) {
      s += ' ';
      AppendNumber(s, im.tvec[i]);
    }
    s += " " + std::to_string(im.camera_id) + " " + im.name + "\n";
    for (size_t i = 0; i < im.points2D.size(); ++i) {
      const ColmapPoint2D& p = im.points2D[i];
      if (i) s += ' ';
      AppendNumber(s, p.x);
      s += ' ';
      AppendNumber(s, p.y);
      s += " " + std::to_string(p.point3D_id);
    }
    s += '\n';
  }
  WriteFile(Path(dir, "images.txt"), s);

  size_t track_total = 0;
  for (const auto& [id, p] : m.points3D) track_total += p.track.size();
  s.clear();
  s += "# 3D point list with one line of data per point:\n";
  s += "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n";
  s += "# Number of points: " + std::to_string(m.points3D.size()) +
       ", mean track length: " + Mean(track_total, m.points3D.size()) + "\n";
  for (const auto& [id, p] : m.points3D) {
    s += std::to_string(id);
    for (int i = 0; i < 3; ++i) {
      s += ' ';
      AppendNumber(s, p.xyz[i]);
    }
    for (int i = 0; i < 3; ++i) s += " " + std::to_string(int(p.rgb[i]));
    s += ' ';
    AppendNumber(s, p.error);
    for (const ColmapTrackElement& e : p.track)
      s += " " + std::to_string(e.image_id) + " " + std::to_string(e.point2D_idx);
    s += '\n';
  }
  WriteFile(Path(dir, "points3D.txt"), s);
}

void WriteColmapModelBinary(const ColmapModel& m, const std::string& dir) {
  CheckModel(m);
  for (const auto& [id, im] : m.images)
    if (im.name.find('\0') != std::string::npos)
      throw std::invalid_argument("image " + std::to_string(id) + ": name holds a NUL byte");
  fs::create_directories(dir);
  ByteWriter w;
  w.U64(m.cameras.size());
  for (const auto& [id, c] : m.cameras) {
    w.U32(id);
    w.I32(ModelForWrite(c).id);
    w.U64(uint64_t(c.width));
    w.U64(uint64_t(c.height));
    for (double p : c.params) w.F64(p);
  }
  WriteFile(Path(dir, "cameras.bin"), w.out);

  w.out.clear();
  w.U64(m.images.size());
  for (const auto& [id, im] : m.images) {
    w.U32(id);
    for (int i = 0; i < 4; ++i) w.F64(im.qvec[i]);
    for (int i = 0; i < 3; ++i) w.F64(im.tvec[i]);
    w.U32(im.camera_id);
    w.out += im.name;
    w.out.push_back('\0');
    w.U64(im.points2D.size());
    for (const ColmapPoint2D& p : im.points2D) {
      w.F64(p.x);
      w.F64(p.y);
      w.U64(p.point3D_id < 0 ? kInvalidPoint3DId : uint64_t(p.point3D_id));
    }
  }
  WriteFile(Path(dir, "images.bin"), w.out);

  w.out.clear();
  w.U64(m.points3D.size());
  for (const auto& [id, p] : m.points3D) {
    w.U64(uint64_t(id));
    for (int i = 0; i < 3; ++i) w.F64(p.xyz[i]);
    for (int i = 0; i < 3; ++i) w.U8(p.rgb[i]);
    w.F64(p.error);
    w.U64(p.track.size());
    for (const ColmapTrackElement& e : p.track) {
      w.U32(e.image_id);
      w.U32(e.point2D_idx);
    }
  }
  WriteFile(Path(dir, "points3D.bin"), w.out);
}

cv::Matx33d QvecToRotation(const cv::Vec4d& q_in) {
  const double n = cv::norm(q_in);
  if (!(n > 0) || !std::isfinite(n)) throw std::invalid_argument("QvecToRotation: zero or non-finite quaternion");
  const cv::Vec4d q = q_in / n;
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  return cv::Matx33d(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y), 2 * (x * y + w * z),
                     1 - 2 * (x * x + z * z), 2 * (y * z - w * x), 2 * (x * z - w * y), 2 * (y * z + w * x),
                     1 - 2 * (x * x + y * y));
}

cv::Vec4d RotationToQvec(const cv::Matx33d& R) {
  // Shepperd: divide by the largest of the four candidate magnitudes.
  cv::Vec4d q;
  const double tr = R(0, 0) + R(1, 1) + R(2, 2);
  if (tr > 0) {
    const double s = 2 * std::sqrt(tr + 1);
    q = {s / 4, (R(2, 1) - R(1, 2)) / s, (R(0, 2) - R(2, 0)) / s, (R(1, 0) - R(0, 1)) / s};
  } else if (R(0, 0) >= R(1, 1) && R(0, 0) >= R(2, 2)) {
    const double s = 2 * std::sqrt(1 + R(0, 0) - R(1, 1) - R(2, 2));
    q = {(R(2, 1) - R(1, 2)) / s, s / 4, (R(0, 1) + R(1, 0)) / s, (R(0, 2) + R(2, 0)) / s};
  } else if (R(1, 1) >= R(2, 2)) {
    const double s = 2 * std::sqrt(1 + R(1, 1) - R(0, 0) - R(2, 2));
    q = {(R(0, 2) - R(2, 0)) / s, (R(0, 1) + R(1, 0)) / s, s / 4, (R(1, 2) + R(2, 1)) / s};
  } else {
    const double s = 2 * std::sqrt(1 + R(2, 2) - R(0, 0) - R(1, 1));
    q = {(R(1, 0) - R(0, 1)) / s, (R(0, 2) + R(2, 0)) / s, (R(1, 2) + R(2, 1)) / s, s / 4};
  }
  q /= cv::norm(q);
  if (q[0] < 0) q = -q;
  return q;
}

}  // namespace dedode::io
