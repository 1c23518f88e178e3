#include "dedode/io/h5_file.h"

#include <ATen/ATen.h>
#include <hdf5.h>

#include <algorithm>
#include <cerrno>
#include <filesystem>
#include <set>
#include <stdexcept>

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
  id_ = H5Fopen(path.c_str(), mode == Mode::kRead ? H5F_ACC_RDONLY : H5F_ACC_RDWR, H5P_DEFAULT);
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

void H5File::CopyGroupTo(const std::string& name, H5File& destination) const {
  if (destination.Exists(name)) throw std::runtime_error(destination.path() + ": '" + name + "' already exists");
  ParentsLcpl lcpl;
  if (H5Ocopy(id_, name.c_str(), destination.id_, name.c_str(), H5P_DEFAULT, lcpl.h.id) < 0)
    throw std::runtime_error("copying '" + name + "' from " + path_ + " to " + destination.path() + " failed");
}

}  // namespace dedode::io
