#include "dedode/io/h5_file.h"

#include <ATen/ATen.h>
#include <hdf5.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <map>
#include <set>
#include <stdexcept>

#include "dedode/io/h5_probe.h"
#include "dedode/util/atomic_file.h"

namespace dedode::io {
namespace {

static_assert(sizeof(hid_t) == sizeof(int64_t), "hid_t is 64-bit since HDF5 1.10");

// Closes an HDF5 handle on scope exit.
struct Handle {
  hid_t id = -1;
  herr_t (*close)(hid_t) = nullptr;
  Handle(hid_t i, herr_t (*c)(hid_t)) : id(i), close(c) {}
  ~Handle() {
    if (id >= 0 && close) close(id);
  }
  Handle(const Handle&) = delete;
};

void SilenceHdf5() {
  static const bool done = [] {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    return true;
  }();
  (void)done;
}

// IEEE binary16 as h5py defines it (numpy float16).
hid_t HalfType() {
  static const hid_t t = [] {
    hid_t h = H5Tcopy(H5T_IEEE_F32LE);
    H5Tset_fields(h, 15, 10, 5, 0, 10);
    H5Tset_size(h, 2);
    H5Tset_ebias(h, 15);
    H5Tlock(h);
    return h;
  }();
  return t;
}

// (file type, memory type) of a tensor dtype.
std::pair<hid_t, hid_t> TypesOf(at::ScalarType s) {
  switch (s) {
    case at::kHalf:
      return {HalfType(), HalfType()};
    case at::kFloat:
      return {H5T_IEEE_F32LE, H5T_NATIVE_FLOAT};
    case at::kDouble:
      return {H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE};
    case at::kShort:
      return {H5T_STD_I16LE, H5T_NATIVE_INT16};
    case at::kInt:
      return {H5T_STD_I32LE, H5T_NATIVE_INT32};
    case at::kLong:
      return {H5T_STD_I64LE, H5T_NATIVE_INT64};
    case at::kByte:
      return {H5T_STD_U8LE, H5T_NATIVE_UINT8};
    default:
      throw std::invalid_argument(std::string("H5File: unsupported tensor dtype ") + c10::toString(s));
  }
}

std::vector<std::string> SplitName(const std::string& name) {
  std::vector<std::string> parts;
  size_t start = 0;
  while (true) {
    const size_t slash = name.find('/', start);
    parts.push_back(name.substr(start, slash == std::string::npos ? std::string::npos : slash - start));
    if (slash == std::string::npos) break;
    start = slash + 1;
  }
  return parts;
}

// Link-creation properties that create missing parent groups.
struct ParentsLcpl {
  Handle h{H5Pcreate(H5P_LINK_CREATE), H5Pclose};
  ParentsLcpl() {
    H5Pset_create_intermediate_group(h.id, 1);
    H5Pset_char_encoding(h.id, H5T_CSET_UTF8);
  }
};

}  // namespace

void CheckH5Name(const std::string& name, const std::string& what) {
  if (name.empty()) throw std::invalid_argument(what + ": empty name");
  for (const std::string& p : SplitName(name)) {
    if (p.empty() || p == "." || p == "..")
      throw std::invalid_argument(what + " '" + name +
                                  "': not usable as an HDF5 name (empty, '.' or '..' component, or a leading or "
                                  "trailing '/')");
  }
}

H5File::H5File(const std::string& path, Mode mode) : path_(path) {
  SilenceHdf5();
  if (mode == Mode::kCreate) {
    // The HDF5 1.8 file format or newer (compact link storage: these files hold many small
    // groups); HDF5 >= 1.8, i.e. every h5py, reads it.
    Handle fapl{H5Pcreate(H5P_FILE_ACCESS), H5Pclose};
    H5Pset_libver_bounds(fapl.id, H5F_LIBVER_V18, H5F_LIBVER_LATEST);
    errno = 0;
    id_ = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl.id);
    if (id_ < 0) {
      const int err = errno;
      std::error_code ec;
      std::filesystem::remove(path, ec);  // a full disk can leave an empty file behind
      throw std::runtime_error(path + ": cannot create HDF5 file" + (err ? ": " + util::WriteErrorText(err) : ""));
    }
    return;
  }
  if (!std::filesystem::is_regular_file(path)) throw std::runtime_error(path + ": file not found");
  if (H5Fis_hdf5(path.c_str()) <= 0) throw std::runtime_error(path + ": not an HDF5 file");
  ProbeH5File(path);  // libhdf5 crashes on some corrupt files: look at it in a child first
  // Objects added to an existing file use the 1.8 format too (as kCreate), also in a file
  // written with h5py's default "earliest" bounds, whose old-style groups are larger.
  Handle fapl{H5Pcreate(H5P_FILE_ACCESS), H5Pclose};
  if (mode == Mode::kReadWrite) H5Pset_libver_bounds(fapl.id, H5F_LIBVER_V18, H5F_LIBVER_LATEST);
  id_ = H5Fopen(path.c_str(), mode == Mode::kRead ? H5F_ACC_RDONLY : H5F_ACC_RDWR, fapl.id);
  if (id_ < 0) throw std::runtime_error(path + ": cannot open HDF5 file (corrupt, or locked by another writer?)");
}

H5File::H5File(H5File&& other) noexcept : path_(std::move(other.path_)), id_(other.id_) { other.id_ = -1; }

H5File::~H5File() {
  if (id_ >= 0) H5Fclose(id_);
}

void H5File::Close() {
  if (id_ < 0) return;
  const herr_t flush = H5Fflush(id_, H5F_SCOPE_LOCAL);
  const herr_t close = H5Fclose(id_);
  id_ = -1;
  if (flush < 0 || close < 0) throw std::runtime_error(path_ + ": writing the HDF5 file failed (disk full?)");
}

bool H5File::Exists(const std::string& name) const {
  std::string prefix;
  for (const std::string& p : SplitName(name)) {
    if (p.empty() || p == "." || p == "..") return false;
    prefix += prefix.empty() ? p : "/" + p;
    const htri_t e = H5Lexists(id_, prefix.c_str(), H5P_DEFAULT);
    if (e <= 0) return false;
    if (H5Oexists_by_name(id_, prefix.c_str(), H5P_DEFAULT) <= 0) return false;  // dangling link
  }
  return true;
}

void H5File::WriteDataset(const std::string& name, const at::Tensor& data) {
  CheckH5Name(name, path_ + ": dataset");
  if (!data.defined() || data.device().type() != c10::kCPU || !data.is_contiguous())
    throw std::invalid_argument(path_ + ": dataset '" + name + "' needs a defined contiguous CPU tensor");
  if (Exists(name)) throw std::invalid_argument(path_ + ": '" + name + "' already exists");
  const auto [file_type, mem_type] = TypesOf(data.scalar_type());
  std::vector<hsize_t> dims(data.sizes().begin(), data.sizes().end());
  Handle space{H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), H5Sclose};
  ParentsLcpl lcpl;
  Handle ds{H5Dcreate2(id_, name.c_str(), file_type, space.id, lcpl.h.id, H5P_DEFAULT, H5P_DEFAULT), H5Dclose};
  if (ds.id < 0) throw std::runtime_error(path_ + ": cannot create dataset '" + name + "'");
  if (data.numel() > 0 && H5Dwrite(ds.id, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data.data_ptr()) < 0)
    throw std::runtime_error(path_ + ": writing dataset '" + name + "' failed (disk full?)");
}

void H5File::WriteAttribute(const std::string& name, const std::string& attribute, double value) {
  Handle obj{H5Oopen(id_, name.c_str(), H5P_DEFAULT), H5Oclose};
  if (obj.id < 0) throw std::runtime_error(path_ + ": no object '" + name + "' for attribute '" + attribute + "'");
  Handle space{H5Screate(H5S_SCALAR), H5Sclose};
  Handle attr{H5Acreate2(obj.id, attribute.c_str(), H5T_IEEE_F64LE, space.id, H5P_DEFAULT, H5P_DEFAULT), H5Aclose};
  if (attr.id < 0 || H5Awrite(attr.id, H5T_NATIVE_DOUBLE, &value) < 0)
    throw std::runtime_error(path_ + ": writing attribute '" + attribute + "' of '" + name + "' failed");
}

void H5File::WriteStringAttribute(const std::string& name, const std::string& attribute, const std::string& value) {
  if (value.size() > kMaxStringAttribute || value.find('\0') != std::string::npos)
    throw std::invalid_argument(path_ + ": string attribute '" + attribute + "' of '" + name + "' must have at most " +
                                std::to_string(kMaxStringAttribute) + " bytes and no NUL");
  Handle obj{H5Oopen(id_, name.c_str(), H5P_DEFAULT), H5Oclose};
  if (obj.id < 0) throw std::runtime_error(path_ + ": no object '" + name + "' for attribute '" + attribute + "'");
  Handle type{H5Tcopy(H5T_C_S1), H5Tclose};
  // An empty string is stored as one NUL byte (HDF5 types have a size >= 1).
  if (type.id < 0 || H5Tset_size(type.id, std::max<size_t>(1, value.size())) < 0 ||
      H5Tset_strpad(type.id, H5T_STR_NULLPAD) < 0)
    throw std::runtime_error(path_ + ": making the string type of attribute '" + attribute + "' failed");
  Handle space{H5Screate(H5S_SCALAR), H5Sclose};
  Handle attr{H5Acreate2(obj.id, attribute.c_str(), type.id, space.id, H5P_DEFAULT, H5P_DEFAULT), H5Aclose};
  std::string buf = value.empty() ? std::string(1, '\0') : value;
  if (attr.id < 0 || H5Awrite(attr.id, type.id, buf.data()) < 0)
    throw std::runtime_error(path_ + ": writing attribute '" + attribute + "' of '" + name + "' failed");
}

std::optional<std::string> H5File::ReadStringAttribute(const std::string& name, const std::string& attribute) const {
  if (!Exists(name)) throw std::runtime_error(path_ + ": no object '" + name + "' for attribute '" + attribute + "'");
  Handle obj{H5Oopen(id_, name.c_str(), H5P_DEFAULT), H5Oclose};
  if (obj.id < 0) throw std::runtime_error(path_ + ": cannot open '" + name + "'");
  const htri_t there = H5Aexists(obj.id, attribute.c_str());
  if (there < 0) throw std::runtime_error(path_ + ": cannot read the attributes of '" + name + "'");
  if (there == 0) return std::nullopt;
  const std::string what = path_ + ": attribute '" + attribute + "' of '" + name + "'";
  Handle attr{H5Aopen(obj.id, attribute.c_str(), H5P_DEFAULT), H5Aclose};
  if (attr.id < 0) throw std::runtime_error(what + " cannot be opened");
  Handle type{H5Aget_type(attr.id), H5Tclose};
  Handle space{H5Aget_space(attr.id), H5Sclose};
  if (type.id < 0 || H5Tget_class(type.id) != H5T_STRING) throw std::runtime_error(what + " is not a string");
  if (space.id < 0 || H5Sget_simple_extent_npoints(space.id) != 1) throw std::runtime_error(what + " is not a scalar");
  std::string buf;
  if (H5Tis_variable_str(type.id) > 0) {
    // h5py's default for str attributes: read into a libhdf5-allocated C string.
    Handle mem{H5Tcopy(H5T_C_S1), H5Tclose};
    if (mem.id < 0 || H5Tset_size(mem.id, H5T_VARIABLE) < 0 || H5Tset_cset(mem.id, H5Tget_cset(type.id)) < 0)
      throw std::runtime_error(what + ": making the string type failed");
    char* p = nullptr;
    if (H5Aread(attr.id, mem.id, &p) < 0) throw std::runtime_error(what + " cannot be read");
    const size_t n = p ? strnlen(p, kMaxStringAttribute + 1) : 0;
    if (n <= kMaxStringAttribute) buf.assign(p ? p : "", n);
    H5free_memory(p);
    if (n > kMaxStringAttribute)
      throw std::runtime_error(what + " is longer than " + std::to_string(kMaxStringAttribute) + " bytes");
  } else {
    const size_t size = H5Tget_size(type.id);
    if (size == 0 || size > kMaxStringAttribute)
      throw std::runtime_error(what + " has " + std::to_string(size) + " bytes, expected 1 to " +
                               std::to_string(kMaxStringAttribute));
    buf.assign(size, '\0');
    if (H5Aread(attr.id, type.id, buf.data()) < 0) throw std::runtime_error(what + " cannot be read");
    buf.resize(std::min(buf.size(), buf.find('\0')));  // NULLPAD / NULLTERM padding
    if (H5Tget_strpad(type.id) == H5T_STR_SPACEPAD)
      while (!buf.empty() && buf.back() == ' ') buf.pop_back();
  }
  return buf;
}

std::vector<int64_t> H5File::DatasetShape(const std::string& name) const {
  if (!Exists(name)) throw std::runtime_error(path_ + ": no dataset '" + name + "'");
  Handle ds{H5Dopen2(id_, name.c_str(), H5P_DEFAULT), H5Dclose};
  if (ds.id < 0) throw std::runtime_error(path_ + ": '" + name + "' is not a dataset");
  Handle space{H5Dget_space(ds.id), H5Sclose};
  const int rank = H5Sget_simple_extent_ndims(space.id);
  if (rank < 0 || rank > 8) throw std::runtime_error(path_ + ": dataset '" + name + "' has an unreadable shape");
  std::vector<hsize_t> dims(static_cast<size_t>(rank));
  H5Sget_simple_extent_dims(space.id, dims.data(), nullptr);
  return std::vector<int64_t>(dims.begin(), dims.end());
}

at::Tensor H5File::ReadDataset(const std::string& name, at::ScalarType dtype, int rank, int64_t max_elements) const {
  const std::vector<int64_t> shape = DatasetShape(name);
  if (static_cast<int>(shape.size()) != rank)
    throw std::runtime_error(path_ + ": dataset '" + name + "' has rank " + std::to_string(shape.size()) +
                             ", expected " + std::to_string(rank));
  int64_t n = 1;
  for (int64_t d : shape) {
    if (d < 0 || d > max_elements || (d > 0 && n > max_elements / d))
      throw std::runtime_error(path_ + ": dataset '" + name + "' has more than " + std::to_string(max_elements) +
                               " elements");
    n *= d;
  }
  // Bounded allocation: HDF5 datasets may be compressed, so a small file could declare a
  // huge dataset of zeros; allow 16 x the file's size + 64 MiB (real features compress < 2x).
  const uint64_t bytes = uint64_t(n) * c10::elementSize(dtype);
  const uint64_t bound = 16 * std::filesystem::file_size(path_) + (uint64_t(64) << 20);
  if (bytes > bound)
    throw std::runtime_error(path_ + ": dataset '" + name + "' would take " + std::to_string(bytes) +
                             " bytes, more than 16 x the file + 64 MiB (" + std::to_string(bound) +
                             "): refused as an allocation-amplifying file");
  Handle ds{H5Dopen2(id_, name.c_str(), H5P_DEFAULT), H5Dclose};
  Handle type{H5Dget_type(ds.id), H5Tclose};
  const H5T_class_t cls = H5Tget_class(type.id);
  if (cls != H5T_FLOAT && cls != H5T_INTEGER)
    throw std::runtime_error(path_ + ": dataset '" + name + "' is not numeric");
  if (dtype != at::kFloat && dtype != at::kDouble && dtype != at::kInt && dtype != at::kLong)
    throw std::invalid_argument(path_ + ": ReadDataset into an unsupported dtype");
  at::Tensor out = at::empty(shape, at::TensorOptions().dtype(dtype));
  if (n > 0 && H5Dread(ds.id, TypesOf(dtype).second, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data_ptr()) < 0)
    throw std::runtime_error(path_ + ": reading dataset '" + name + "' failed (corrupt file or out-of-range values?)");
  return out;
}

namespace {

herr_t CollectParents(hid_t, const char* name, const H5O_info_t* info, void* data) {
  if (info->type == H5O_TYPE_DATASET) {
    const std::string n(name);
    const size_t slash = n.rfind('/');
    if (slash != std::string::npos) static_cast<std::set<std::string>*>(data)->insert(n.substr(0, slash));
  }
  return 0;
}

}  // namespace

std::vector<std::string> H5File::LeafGroups() const {
  std::set<std::string> groups;
  if (H5Ovisit2(id_, H5_INDEX_NAME, H5_ITER_INC, CollectParents, &groups, H5O_INFO_BASIC) < 0)
    throw std::runtime_error(path_ + ": listing the file's groups failed (corrupt file?)");
  return std::vector<std::string>(groups.begin(), groups.end());
}

namespace {

// Our own recursive copy instead of H5Ocopy: libhdf5 1.10's H5Ocopy crashes (H5T_close_real)
// when a write fails part-way, e.g. on a full disk; plain reads and writes return the error.
struct GroupCopy {
  std::string from, to;  // file paths, for messages
  uint64_t* budget;      // data bytes the copy may still write (hostile files declare sparse huge datasets)
  uint64_t block_bytes;  // most bytes read at once (datasets are copied in row blocks)
  std::map<haddr_t, std::string>* copied;  // source object address -> its copy's absolute path: an object
                                           // reached by several hard links is copied once, then linked

  // `writing`: the destination refused a write (the usual cause: a full disk).
  [[noreturn]] void Fail(const std::string& what, bool writing = true) const {
    throw std::runtime_error("copying " + what + " from " + from + " to " + to + " failed" +
                             (writing ? " (disk full?)" : ""));
  }
  static bool VariableLength(hid_t type) { return H5Tdetect_class(type, H5T_VLEN) > 0 || H5Tis_variable_str(type) > 0; }

  void Attributes(hid_t src, hid_t dst, const std::string& where) const {
    H5O_info_t info;
    if (H5Oget_info2(src, &info, H5O_INFO_NUM_ATTRS) < 0) Fail("the attributes of '" + where + "'", false);
    for (hsize_t i = 0; i < info.num_attrs; ++i) {
      Handle a{H5Aopen_by_idx(src, ".", H5_INDEX_CRT_ORDER, H5_ITER_INC, i, H5P_DEFAULT, H5P_DEFAULT), H5Aclose};
      if (a.id < 0) a.id = H5Aopen_by_idx(src, ".", H5_INDEX_NAME, H5_ITER_INC, i, H5P_DEFAULT, H5P_DEFAULT);
      if (a.id < 0) Fail("an attribute of '" + where + "'", false);
      char name[256] = {0};
      const ssize_t name_len = H5Aget_name(a.id, sizeof name, name);
      if (name_len < 0 || name_len >= ssize_t(sizeof name))
        Fail("an attribute of '" + where + "' (unreadable, or a name over 255 bytes)", false);
      Handle type{H5Aget_type(a.id), H5Tclose};
      Handle space{H5Aget_space(a.id), H5Sclose};
      const hssize_t n = H5Sget_simple_extent_npoints(space.id);
      const size_t size = H5Tget_size(type.id);
      if (n < 0 || size == 0 || uint64_t(n) > std::min(block_bytes, *budget) / size)
        Fail("attribute '" + std::string(name) + "' of '" + where + "' (unreadable or too large)", false);
      *budget -= uint64_t(n) * size;
      std::vector<char> buf(size_t(n) * size + 1);
      if (H5Aread(a.id, type.id, buf.data()) < 0)
        Fail("attribute '" + std::string(name) + "' of '" + where + "'", false);
      Handle out{H5Acreate2(dst, name, type.id, space.id, H5P_DEFAULT, H5P_DEFAULT), H5Aclose};
      const bool ok = out.id >= 0 && H5Awrite(out.id, type.id, buf.data()) >= 0;
      if (VariableLength(type.id)) H5Dvlen_reclaim(type.id, space.id, H5P_DEFAULT, buf.data());
      if (!ok) Fail("attribute '" + std::string(name) + "' of '" + where + "'");
    }
  }

  void Dataset(hid_t src_parent, const char* name, hid_t dst_parent, const std::string& where) const {
    Handle src{H5Dopen2(src_parent, name, H5P_DEFAULT), H5Dclose};
    if (src.id < 0) Fail("dataset '" + where + "'", false);
    Handle type{H5Dget_type(src.id), H5Tclose};
    Handle space{H5Dget_space(src.id), H5Sclose};
    Handle dcpl{H5Dget_create_plist(src.id), H5Pclose};
    const int rank = H5Sget_simple_extent_ndims(space.id);
    const size_t size = H5Tget_size(type.id);
    if (rank < 0 || rank > 32 || size == 0) Fail("dataset '" + where + "' (unreadable shape or type)", false);
    std::vector<hsize_t> dims(static_cast<size_t>(rank));
    H5Sget_simple_extent_dims(space.id, dims.data(), nullptr);
    Handle dst{H5Dcreate2(dst_parent, name, type.id, space.id, H5P_DEFAULT, dcpl.id, H5P_DEFAULT), H5Dclose};
    if (dst.id < 0) Fail("dataset '" + where + "'");
    Attributes(src.id, dst.id, where);
    // Rows (index 0) in blocks of at most block_bytes; a scalar is one block.
    uint64_t row = size;
    for (int d = 1; d < rank; ++d) {
      if (dims[size_t(d)] && row > block_bytes / dims[size_t(d)])
        Fail("dataset '" + where + "' (rows too large)", false);
      row *= dims[size_t(d)];
    }
    if (H5Sget_simple_extent_type(space.id) == H5S_NULL) return;  // h5py.Empty: no data
    const hsize_t rows = rank == 0 ? 1 : dims[0];
    if (row == 0 || rows == 0) return;
    if (row > block_bytes) Fail("dataset '" + where + "' (rows too large)", false);
    if (rows > *budget / row)
      Fail("dataset '" + where + "' (" + std::to_string(rows) + " rows of " + std::to_string(row) +
               " bytes: more than 16 x the file + 64 MiB in all; refused as an allocation-amplifying file)",
           false);
    *budget -= rows * row;
    const hsize_t step = std::max<hsize_t>(1, block_bytes / row);
    std::vector<char> buf(size_t(std::min(step, rows) * row));
    const bool vlen = VariableLength(type.id);
    for (hsize_t r0 = 0; r0 < rows; r0 += step) {
      const hsize_t nrows = std::min(step, rows - r0);
      std::vector<hsize_t> start(size_t(rank), 0), count(dims);
      Handle file_space{H5Scopy(space.id), H5Sclose};
      Handle mem_space{rank == 0 ? H5Screate(H5S_SCALAR) : H5Screate_simple(rank, count.data(), nullptr), H5Sclose};
      if (rank > 0) {
        start[0] = r0;
        count[0] = nrows;
        H5Sselect_hyperslab(file_space.id, H5S_SELECT_SET, start.data(), nullptr, count.data(), nullptr);
        H5Sset_extent_simple(mem_space.id, rank, count.data(), nullptr);
      }
      if (H5Dread(src.id, type.id, mem_space.id, file_space.id, H5P_DEFAULT, buf.data()) < 0)
        Fail("dataset '" + where + "' (reading)", false);
      const bool ok = H5Dwrite(dst.id, type.id, mem_space.id, file_space.id, H5P_DEFAULT, buf.data()) >= 0;
      if (vlen) H5Dvlen_reclaim(type.id, mem_space.id, H5P_DEFAULT, buf.data());
      if (!ok) Fail("dataset '" + where + "'");
    }
  }

  void Group(hid_t src, hid_t dst, const std::string& where, int depth) const {
    if (depth > 64) Fail("group '" + where + "' (nested more than 64 deep)", false);
    Attributes(src, dst, where);
    H5G_info_t info;
    if (H5Gget_info(src, &info) < 0) Fail("group '" + where + "'", false);
    for (hsize_t i = 0; i < info.nlinks; ++i) {
      const ssize_t len = H5Lget_name_by_idx(src, ".", H5_INDEX_NAME, H5_ITER_INC, i, nullptr, 0, H5P_DEFAULT);
      if (len <= 0 || len > 4096) Fail("a link of '" + where + "'", false);
      std::string child(size_t(len) + 1, '\0');
      H5Lget_name_by_idx(src, ".", H5_INDEX_NAME, H5_ITER_INC, i, child.data(), child.size(), H5P_DEFAULT);
      child.resize(size_t(len));
      const std::string path = where + "/" + child;
      H5L_info_t link;
      if (H5Lget_info(src, child.c_str(), &link, H5P_DEFAULT) < 0) Fail("link '" + path + "'", false);
      if (link.type == H5L_TYPE_SOFT) {
        std::vector<char> target(link.u.val_size + 1, 0);
        if (H5Lget_val(src, child.c_str(), target.data(), target.size(), H5P_DEFAULT) < 0)
          Fail("soft link '" + path + "'", false);
        if (H5Lcreate_soft(target.data(), dst, child.c_str(), H5P_DEFAULT, H5P_DEFAULT) < 0)
          Fail("soft link '" + path + "'");
        continue;
      }
      if (link.type != H5L_TYPE_HARD)
        throw std::runtime_error(from + ": '" + path + "' is an external or user-defined link: not copied");
      H5O_info_t obj;
      if (H5Oget_info_by_name2(src, child.c_str(), &obj, H5O_INFO_BASIC, H5P_DEFAULT) < 0)
        Fail("'" + path + "'", false);
      if (const auto seen = copied->find(obj.addr); seen != copied->end()) {  // another link to it (or a cycle)
        if (H5Lcreate_hard(dst, seen->second.c_str(), dst, child.c_str(), H5P_DEFAULT, H5P_DEFAULT) < 0)
          Fail("hard link '" + path + "'");
        continue;
      }
      (*copied)[obj.addr] = "/" + path;
      if (obj.type == H5O_TYPE_GROUP) {
        Handle s{H5Gopen2(src, child.c_str(), H5P_DEFAULT), H5Gclose};
        if (s.id < 0) Fail("group '" + path + "'", false);
        Handle d{H5Gcreate2(dst, child.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose};
        if (d.id < 0) Fail("group '" + path + "'");
        Group(s.id, d.id, path, depth + 1);
      } else if (obj.type == H5O_TYPE_DATASET) {
        Dataset(src, child.c_str(), dst, path);
      } else {
        throw std::runtime_error(from + ": '" + path + "' is a named datatype: not copied");
      }
    }
  }
};

}  // namespace

uint64_t H5File::CopyBudget() const { return 16 * std::filesystem::file_size(path_) + (uint64_t(64) << 20); }

void H5File::CopyGroupTo(const std::string& name, H5File& destination, uint64_t* budget) const {
  if (destination.Exists(name)) throw std::runtime_error(destination.path() + ": '" + name + "' already exists");
  Handle src{H5Gopen2(id_, name.c_str(), H5P_DEFAULT), H5Gclose};
  if (src.id < 0) throw std::runtime_error(path_ + ": no group '" + name + "'");
  uint64_t own_budget = CopyBudget();
  std::map<haddr_t, std::string> copied;
  GroupCopy copy{path_, destination.path(), budget ? budget : &own_budget, uint64_t(64) << 20, &copied};
  H5O_info_t top;
  if (H5Oget_info2(src.id, &top, H5O_INFO_BASIC) >= 0) copied[top.addr] = "/" + name;
  ParentsLcpl lcpl;
  Handle dst{H5Gcreate2(destination.id_, name.c_str(), lcpl.h.id, H5P_DEFAULT, H5P_DEFAULT), H5Gclose};
  if (dst.id < 0) copy.Fail("group '" + name + "'");
  copy.Group(src.id, dst.id, name, 0);
}

}  // namespace dedode::io
