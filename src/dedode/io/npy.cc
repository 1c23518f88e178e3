#include "dedode/io/npy.h"

#include <ATen/ATen.h>

#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "dedode/util/atomic_file.h"

namespace dedode::io {
namespace {

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open file");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Value of `key` in the header dict, as raw text up to the next top-level comma / brace.
std::string HeaderField(const std::string& h, const std::string& key, const std::string& src) {
  const std::string k = "'" + key + "'";
  size_t p = h.find(k);
  if (p == std::string::npos) throw std::runtime_error(src + ": .npy header lacks " + k);
  p = h.find(':', p + k.size());
  if (p == std::string::npos) throw std::runtime_error(src + ": malformed .npy header");
  ++p;
  while (p < h.size() && h[p] == ' ') ++p;
  size_t e = p;
  if (p < h.size() && h[p] == '(') {
    e = h.find(')', p);
    if (e == std::string::npos) throw std::runtime_error(src + ": malformed .npy shape");
    return h.substr(p, e - p + 1);
  }
  while (e < h.size() && h[e] != ',' && h[e] != '}') ++e;
  std::string v = h.substr(p, e - p);
  while (!v.empty() && v.back() == ' ') v.pop_back();
  return v;
}

at::ScalarType DtypeOf(const std::string& descr, const std::string& src) {
  std::string d = descr;
  if (d.size() >= 2 && (d.front() == '\'' || d.front() == '"')) d = d.substr(1, d.size() - 2);
  if (d.size() < 2) throw std::runtime_error(src + ": bad .npy dtype " + descr);
  const char order = d[0];
  const std::string t = d.substr(1);
  if (order == '>' && t != "u1" && t != "i1" && t != "b1")
    throw std::runtime_error(src + ": big-endian .npy data (" + d + ") is not supported");
  if (t == "f4") return at::kFloat;
  if (t == "f8") return at::kDouble;
  if (t == "f2") return at::kHalf;
  if (t == "i8") return at::kLong;
  if (t == "i4") return at::kInt;
  if (t == "i2") return at::kShort;
  if (t == "i1") return at::kChar;
  if (t == "u1") return at::kByte;
  if (t == "b1") return at::kBool;
  throw std::runtime_error(src + ": unsupported .npy dtype " + d);
}

const char* DescrOf(at::ScalarType t) {
  switch (t) {
    case at::kFloat:
      return "<f4";
    case at::kDouble:
      return "<f8";
    case at::kHalf:
      return "<f2";
    case at::kLong:
      return "<i8";
    case at::kInt:
      return "<i4";
    case at::kShort:
      return "<i2";
    case at::kChar:
      return "|i1";
    case at::kByte:
      return "|u1";
    case at::kBool:
      return "|b1";
    default:
      throw std::runtime_error(std::string("WriteNpy: unsupported dtype ") + at::toString(t));
  }
}

}  // namespace

at::Tensor ParseNpy(const std::string& b, const std::string& src) {
  if (b.size() < 10 || b.compare(0, 6, "\x93NUMPY") != 0)
    throw std::runtime_error(src + ": not a .npy file (bad magic)");
  const int major = static_cast<unsigned char>(b[6]);
  size_t header_len, header_start;
  if (major == 1) {
    header_len = static_cast<unsigned char>(b[8]) | (static_cast<unsigned char>(b[9]) << 8);
    header_start = 10;
  } else if (major == 2 || major == 3) {
    if (b.size() < 12) throw std::runtime_error(src + ": truncated .npy header");
    header_len = 0;
    for (int k = 0; k < 4; ++k) header_len |= size_t(static_cast<unsigned char>(b[8 + k])) << (8 * k);
    header_start = 12;
  } else {
    throw std::runtime_error(src + ": unsupported .npy version " + std::to_string(major));
  }
  if (header_len > b.size() - header_start)
    throw std::runtime_error(src + ": .npy header length " + std::to_string(header_len) + " exceeds the file");
  const std::string h = b.substr(header_start, header_len);
  const at::ScalarType dtype = DtypeOf(HeaderField(h, "descr", src), src);
  const std::string fortran = HeaderField(h, "fortran_order", src);
  if (fortran != "False" && fortran != "True") throw std::runtime_error(src + ": bad fortran_order " + fortran);
  std::string shape_s = HeaderField(h, "shape", src);
  std::vector<int64_t> shape;
  {
    if (shape_s.size() < 2 || shape_s.front() != '(' || shape_s.back() != ')')
      throw std::runtime_error(src + ": bad .npy shape " + shape_s);
    std::string inner = shape_s.substr(1, shape_s.size() - 2);
    std::stringstream ss(inner);
    std::string tok;
    while (std::getline(ss, tok, ',')) {
      size_t a = tok.find_first_not_of(' '), z = tok.find_last_not_of(' ');
      if (a == std::string::npos) continue;
      tok = tok.substr(a, z - a + 1);
      if (tok.empty() || tok.find_first_not_of("0123456789") != std::string::npos || tok.size() > 15)
        throw std::runtime_error(src + ": bad .npy shape entry '" + tok + "'");
      shape.push_back(std::stoll(tok));
    }
    if (shape.size() > 32) throw std::runtime_error(src + ": too many .npy dimensions");
  }
  const size_t data_start = header_start + header_len;
  const uint64_t elem = at::elementSize(dtype);
  uint64_t numel = 1;
  for (int64_t s : shape) {
    if (s != 0 && numel > (uint64_t(1) << 62) / uint64_t(s)) throw std::runtime_error(src + ": .npy shape overflows");
    numel *= uint64_t(s);
  }
  const uint64_t avail = b.size() - data_start;
  if (numel > avail / elem || numel * elem != avail)
    throw std::runtime_error(src + ": .npy header declares " + std::to_string(numel) + " elements (" +
                             std::to_string(numel * elem) + " bytes) but the file holds " + std::to_string(avail) +
                             " data bytes");
  at::Tensor t;
  if (fortran == "True") {
    std::vector<int64_t> rev(shape.rbegin(), shape.rend());
    t = at::empty(rev, at::TensorOptions().dtype(dtype));
    if (numel) std::memcpy(t.data_ptr(), b.data() + data_start, numel * elem);
    std::vector<int64_t> perm;
    for (int64_t d = int64_t(shape.size()) - 1; d >= 0; --d) perm.push_back(d);
    t = t.permute(perm).contiguous();
  } else {
    t = at::empty(shape, at::TensorOptions().dtype(dtype));
    if (numel) std::memcpy(t.data_ptr(), b.data() + data_start, numel * elem);
  }
  return t;
}

at::Tensor ReadNpy(const std::string& path) { return ParseNpy(ReadFile(path), path); }

std::string EncodeNpy(const at::Tensor& tensor) {
  at::Tensor t = tensor.detach().to(at::kCPU).contiguous();
  std::string shape = "(";
  for (int64_t d = 0; d < t.dim(); ++d)
    shape += std::to_string(t.size(d)) + (t.dim() == 1 ? "," : (d + 1 < t.dim() ? ", " : ""));
  shape += ")";
  std::string header =
      std::string("{'descr': '") + DescrOf(t.scalar_type()) + "', 'fortran_order': False, 'shape': " + shape + ", }";
  const size_t total = 10 + header.size() + 1;
  header += std::string((64 - total % 64) % 64, ' ') + "\n";
  const uint16_t len = static_cast<uint16_t>(header.size());
  std::string out = "\x93NUMPY\x01";
  out.push_back('\0');
  out.push_back(static_cast<char>(len & 0xFF));
  out.push_back(static_cast<char>(len >> 8));
  out += header;
  out.append(static_cast<const char*>(t.data_ptr()), t.nbytes());
  return out;
}

void WriteNpy(const at::Tensor& tensor, const std::string& path) { util::WriteFileAtomically(path, EncodeNpy(tensor)); }

}  // namespace dedode::io
