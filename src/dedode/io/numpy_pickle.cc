#include "dedode/io/numpy_pickle.h"

#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace dedode::io {
namespace {

using Kind = PickleValue::Kind;

struct NumpyDtype {
  char kind = 'f';
  int itemsize = 8;
  char byteorder = '=';
};

bool Is(const std::string& g, const char* name) {
  return g == std::string("numpy.core.multiarray.") + name || g == std::string("numpy._core.multiarray.") + name;
}

NumpyDtype ParseDtype(const std::string& code) {
  NumpyDtype d;
  std::string c = code;
  if (!c.empty() && (c[0] == '<' || c[0] == '>' || c[0] == '|' || c[0] == '=')) {
    d.byteorder = c[0];
    c = c.substr(1);
  }
  if (c.size() < 2 || std::string("fiubO").find(c[0]) == std::string::npos)
    throw std::runtime_error("unsupported numpy dtype '" + code + "'");
  d.kind = c[0];
  const std::string n = c.substr(1);
  if (n != "1" && n != "2" && n != "4" && n != "8") throw std::runtime_error("unsupported numpy dtype '" + code + "'");
  d.itemsize = std::stoi(n);
  if (d.kind == 'O' && d.itemsize != 8) throw std::runtime_error("unsupported numpy dtype '" + code + "'");
  if (d.kind == 'f' && d.itemsize == 1) throw std::runtime_error("unsupported numpy dtype '" + code + "'");
  return d;
}

const NumpyDtype* DtypeOf(const PickleValue& v) {
  if (v.kind != Kind::kObject || v.type != "numpy.dtype") return nullptr;
  return static_cast<const NumpyDtype*>(v.object.get());
}

NumpyArray* MutableArray(const PickleValue& v) {
  if (v.kind != Kind::kObject || (v.type != "numpy.ndarray" && v.type != "numpy.scalar")) return nullptr;
  return static_cast<NumpyArray*>(v.object.get());
}

}  // namespace

int64_t NumpyArray::numel() const {
  int64_t n = 1;
  for (int64_t s : shape) n *= s;
  return n;
}

double NumpyArray::at(int64_t i) const {
  if (kind == 'O') throw std::runtime_error("numpy object array has no numeric elements");
  if (i < 0 || i >= numel()) throw std::out_of_range("numpy element index");
  int64_t idx = i;
  if (fortran && shape.size() > 1) {  // C-order index -> Fortran storage offset
    int64_t rem = i, stride = 1;
    std::vector<int64_t> sub(shape.size());
    for (int64_t d = int64_t(shape.size()) - 1; d >= 0; --d) {
      sub[d] = rem % shape[d];
      rem /= shape[d];
    }
    idx = 0;
    for (size_t d = 0; d < shape.size(); ++d) {
      idx += sub[d] * stride;
      stride *= shape[d];
    }
  }
  const char* p = data.data() + idx * itemsize;
  switch (kind) {
    case 'b':
      return p[0] ? 1.0 : 0.0;
    case 'f':
      if (itemsize == 8) {
        double v;
        std::memcpy(&v, p, 8);
        return v;
      }
      if (itemsize == 4) {
        float v;
        std::memcpy(&v, p, 4);
        return v;
      }
      {
        uint16_t h;
        std::memcpy(&h, p, 2);
        const int e = (h >> 10) & 0x1F, m = h & 0x3FF;
        const double s = (h & 0x8000) ? -1 : 1;
        if (e == 0) return s * std::ldexp(m, -24);
        if (e == 31) return m ? NAN : s * INFINITY;
        return s * std::ldexp(1024 + m, e - 25);
      }
    case 'i': {
      int64_t v = 0;
      std::memcpy(&v, p, itemsize);
      if (itemsize < 8 && (static_cast<unsigned char>(p[itemsize - 1]) & 0x80))
        v = int64_t(uint64_t(v) | (~uint64_t(0) << (8 * itemsize)));  // sign-extend
      return double(v);
    }
    case 'u': {
      uint64_t v = 0;
      std::memcpy(&v, p, itemsize);
      return double(v);
    }
  }
  throw std::runtime_error("bad numpy kind");
}

PickleHooks NumpyHooks(const PickleHooks& base) {
  PickleHooks h;
  h.persistent_load = base.persistent_load;
  h.reduce = [base](const std::string& g, const PickleValue& args) -> PickleValuePtr {
    if (Is(g, "_reconstruct")) {
      // _reconstruct(numpy.ndarray, (0,), b'b'): an empty array to be filled by BUILD.
      if (args.items.size() != 3 || args.items[0]->kind != Kind::kGlobal || (args.items[0]->s != "numpy.ndarray"))
        throw std::runtime_error("numpy _reconstruct only accepted for numpy.ndarray");
      return PickleValue::Object("numpy.ndarray", std::make_shared<NumpyArray>());
    }
    if (g == "numpy.dtype") {
      if (args.items.empty() || args.items[0]->kind != Kind::kString)
        throw std::runtime_error("numpy.dtype needs a type code string");
      return PickleValue::Object("numpy.dtype", std::make_shared<NumpyDtype>(ParseDtype(args.items[0]->s)));
    }
    if (Is(g, "scalar")) {
      if (args.items.size() != 2 || !DtypeOf(*args.items[0]) || args.items[1]->kind != Kind::kBytes)
        throw std::runtime_error("numpy scalar needs (dtype, bytes)");
      const NumpyDtype& d = *DtypeOf(*args.items[0]);
      if (d.kind == 'O' || int(args.items[1]->s.size()) != d.itemsize)
        throw std::runtime_error("numpy scalar of the wrong size");
      auto a = std::make_shared<NumpyArray>();
      a->kind = d.kind;
      a->itemsize = d.itemsize;
      a->data = args.items[1]->s;
      return PickleValue::Object("numpy.scalar", a);
    }
    return base.reduce ? base.reduce(g, args) : nullptr;
  };
  h.build = [base](PickleValuePtr obj, const PickleValue& state) -> PickleValuePtr {
    if (const NumpyDtype* d = DtypeOf(*obj)) {
      // (version, byteorder, subarray, names, fields, elsize, alignment, flags)
      if (state.kind != Kind::kTuple || state.items.size() < 5 || state.items[1]->kind != Kind::kString ||
          state.items[2]->kind != Kind::kNone || state.items[3]->kind != Kind::kNone)
        throw std::runtime_error("unsupported numpy dtype state (structured or sub-array dtype)");
      const std::string& bo = state.items[1]->s;
      if (bo == ">" && d->itemsize > 1) throw std::runtime_error("big-endian numpy data is not supported");
      static_cast<NumpyDtype*>(obj->object.get())->byteorder = bo.empty() ? '=' : bo[0];
      return obj;
    }
    if (NumpyArray* a = MutableArray(*obj); a && obj->type == "numpy.ndarray") {
      // (version, shape, dtype, is_fortran, data)
      if (state.kind != Kind::kTuple || state.items.size() != 5 || !DtypeOf(*state.items[2]) ||
          state.items[3]->kind != Kind::kBool)
        throw std::runtime_error("malformed numpy array state");
      const PickleValue& shape = *state.items[1];
      if (shape.kind != Kind::kTuple || shape.items.size() > 32) throw std::runtime_error("bad numpy shape");
      uint64_t n = 1;
      for (const auto& s : shape.items) {
        if (s->kind != Kind::kInt || s->i < 0) throw std::runtime_error("bad numpy shape entry");
        if (s->i && n > (uint64_t(1) << 40) / uint64_t(s->i)) throw std::runtime_error("numpy shape overflows");
        n *= uint64_t(s->i);
        a->shape.push_back(s->i);
      }
      const NumpyDtype& d = *DtypeOf(*state.items[2]);
      a->kind = d.kind;
      a->itemsize = d.itemsize;
      a->fortran = state.items[3]->b;
      const PickleValue& data = *state.items[4];
      if (d.kind == 'O') {
        if (data.kind != Kind::kList || data.items.size() != n)
          throw std::runtime_error("numpy object array: " + std::to_string(n) + " elements declared, " +
                                   data.Describe() + " given");
        obj->items = data.items;  // visible to the unpickler's cycle / depth checks
      } else {
        if (data.kind != Kind::kBytes || data.s.size() != n * uint64_t(d.itemsize))
          throw std::runtime_error("numpy array: " + std::to_string(n * d.itemsize) + " data bytes declared, " +
                                   data.Describe() + " given");
        a->data = data.s;
      }
      return obj;
    }
    return base.build ? base.build(obj, state) : nullptr;
  };
  return h;
}

const NumpyArray* NumpyOf(const PickleValue& v) { return MutableArray(v); }

PickleValuePtr LoadNumpyPickle(const std::string& path, const PickleLimits& limits) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open file");
  std::ostringstream ss;
  ss << in.rdbuf();
  std::string bytes = ss.str();
  if (bytes.compare(0, 6, "\x93NUMPY") == 0) {
    // .npy with an object array: the payload after the header is a pickle.
    if (bytes.size() < 10 || static_cast<unsigned char>(bytes[6]) != 1)
      throw std::runtime_error(path + ": unsupported .npy header for a pickled object array");
    const size_t hl =
        size_t(static_cast<unsigned char>(bytes[8])) | (size_t(static_cast<unsigned char>(bytes[9])) << 8);
    const size_t start = 10 + hl;
    if (start > bytes.size() || bytes.substr(10, hl).find("'|O'") == std::string::npos)
      throw std::runtime_error(path + ": .npy file does not hold a pickled object array");
    bytes = bytes.substr(start);
    PickleValuePtr v = Unpickle(bytes, NumpyHooks(), path, limits);
    const NumpyArray* a = NumpyOf(*v);
    if (a && a->kind == 'O' && a->shape.empty() && v->items.size() == 1) return v->items[0];  // np.save(dict)
    return v;
  }
  return Unpickle(bytes, NumpyHooks(), path, limits);
}

std::vector<double> ToDoubles(const PickleValue& v, const std::string& what) {
  const NumpyArray* a = NumpyOf(v);
  std::vector<double> out;
  if (a && a->kind != 'O') {
    for (int64_t i = 0; i < a->numel(); ++i) out.push_back(a->at(i));
    return out;
  }
  if (v.kind == Kind::kFloat) return {v.f};
  if (v.kind == Kind::kInt) return {double(v.i)};
  if (v.kind == Kind::kList || v.kind == Kind::kTuple) {
    for (const auto& x : v.items) {
      auto sub = ToDoubles(*x, what);
      out.insert(out.end(), sub.begin(), sub.end());
    }
    return out;
  }
  throw std::runtime_error(what + ": expected a numeric array, got " + v.Describe());
}

cv::Matx33d ToMatx33(const PickleValue& v, const std::string& what) {
  const auto d = ToDoubles(v, what);
  if (d.size() != 9) throw std::runtime_error(what + ": expected 3x3 values, got " + std::to_string(d.size()));
  return cv::Matx33d(d.data());
}

cv::Matx44d ToMatx44(const PickleValue& v, const std::string& what) {
  const auto d = ToDoubles(v, what);
  if (d.size() != 16) throw std::runtime_error(what + ": expected 4x4 values, got " + std::to_string(d.size()));
  return cv::Matx44d(d.data());
}

const PickleValue& RequireField(const PickleValue& d, const std::string& key, const std::string& source) {
  PickleValuePtr v = d.Get(key);
  if (!v) throw std::runtime_error(source + ": no '" + key + "' in " + d.Describe());
  return *v;
}

const std::vector<PickleValuePtr>& ObjectElements(const PickleValue& v, const std::string& what) {
  if (v.kind == PickleValue::Kind::kList || v.kind == PickleValue::Kind::kTuple) return v.items;
  const NumpyArray* a = NumpyOf(v);
  if (a && a->kind == 'O' && a->shape.size() == 1) return v.items;
  throw std::runtime_error(what + ": expected a list or 1-D object array, got " + v.Describe());
}

}  // namespace dedode::io
