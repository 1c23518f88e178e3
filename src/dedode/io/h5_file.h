// A small HDF5 file (libhdf5's C API), for the hloc-layout feature and match files
// (interop/) and MegaDepth depth maps (io/depth_h5.h): nested
// groups addressed by '/'-separated names (as h5py does), datasets written from and read
// into CPU tensors, and the "leaf groups" (groups that hold datasets) a file contains.
// float16 datasets use the IEEE half layout h5py reads as numpy float16.
//
// Reads never trust the file: ranks, shapes and element counts are checked against the
// caller's expectation and bound before anything is allocated, and every error names the
// file and the dataset.
#pragma once

#include <ATen/core/Tensor.h>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace dedode::io {

class H5File {
 public:
  enum class Mode {
    kRead,       // an existing file, read only
    kCreate,     // a new file (an existing one is truncated)
    kReadWrite,  // an existing file, read and write
  };
  H5File(const std::string& path, Mode mode);
  ~H5File();
  H5File(H5File&& other) noexcept;
  H5File& operator=(H5File&&) = delete;
  H5File(const H5File&) = delete;

  const std::string& path() const { return path_; }

  // Whether the object at `name` ("a/b/c") exists (every component is checked in turn, so
  // a missing parent is "no", not an error).
  bool Exists(const std::string& name) const;

  // Writes a contiguous CPU tensor (float16/32/64, int16/32/64, uint8) as dataset `name`,
  // creating missing parent groups; the stored type is the tensor's (little-endian).
  void WriteDataset(const std::string& name, const at::Tensor& data);
  // A scalar float64 attribute on the object `name`.
  void WriteAttribute(const std::string& name, const std::string& attribute, double value);
  // A scalar fixed-length string attribute (ASCII, null-padded; h5py reads it as bytes) on
  // the object `name`; `value` holds at most kMaxStringAttribute bytes and no NUL.
  void WriteStringAttribute(const std::string& name, const std::string& attribute, const std::string& value);
  // The string attribute `attribute` of object `name` (fixed-length, NUL- or space-padded,
  // or variable-length as h5py writes str), or nullopt when the object has no such
  // attribute. Throws naming the file when the object is missing or the attribute is not a
  // scalar string of at most kMaxStringAttribute bytes.
  std::optional<std::string> ReadStringAttribute(const std::string& name, const std::string& attribute) const;
  static constexpr size_t kMaxStringAttribute = 4096;
  // Dataset `name` converted to `dtype` (float32/64, int32/64). Refuses a rank other than
  // `rank` and more than `max_elements` elements.
  at::Tensor ReadDataset(const std::string& name, at::ScalarType dtype, int rank, int64_t max_elements) const;
  // The shape of dataset `name`.
  std::vector<int64_t> DatasetShape(const std::string& name) const;

  // Full names (no leading '/') of every group that directly holds a dataset, sorted.
  std::vector<std::string> LeafGroups() const;
  // Copies the group `name` with everything under it into `destination` under the same
  // name (parents created). Throws if the destination already has it. An object reached by
  // several hard links is copied once and linked again. `budget`: data bytes the copy may
  // write, decreased as it goes (shared by the calls of one merge; default CopyBudget()).
  void CopyGroupTo(const std::string& name, H5File& destination, uint64_t* budget = nullptr) const;
  // 16 x the file's size + 64 MiB: what copies of its groups may write in all (real
  // features compress < 2x; a hostile file can declare huge unwritten datasets).
  uint64_t CopyBudget() const;

  // Flushes and closes (also done by the destructor, which cannot report errors).
  void Close();

 private:
  std::string path_;
  int64_t id_ = -1;  // hid_t
};

// Throws std::invalid_argument unless `name` is usable as an HDF5 path: non-empty, no
// leading or trailing '/', no empty, "." or ".." component. `what` names the caller's role.
void CheckH5Name(const std::string& name, const std::string& what);

}  // namespace dedode::io
