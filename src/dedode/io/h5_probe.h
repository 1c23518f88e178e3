// A first look at an HDF5 file in a forked child process, before this process opens it.
// libhdf5 1.10 trusts the sizes in a file's metadata: a corrupt local heap of a 4.5 KB file
// makes it allocate ~2^64 bytes, not check the failed allocation and write through a null
// pointer (SIGSEGV, h5py crashes the same way). Our bounds cannot reach inside the library,
// so the child opens the file and walks all of its metadata (every link, object header,
// dataspace, datatype and attribute, no raw data); if that kills the child, or runs past the
// time limit, the file is refused here with an error instead of taking the process down.
#pragma once

#include <string>

namespace dedode::io {

struct H5ProbeOptions {
  double timeout_s = 120;  // a child still walking after this is killed and the file refused
  void Check() const;      // throws std::invalid_argument naming the bad option
};

// Throws std::runtime_error naming the file when libhdf5 crashed (the signal) or hung on
// its metadata. A file libhdf5 merely reports errors on passes (the caller's own open gives
// the specific error). Each (path, size, modification time) is probed once per process.
void ProbeH5File(const std::string& path, const H5ProbeOptions& options = {});
// Records the file as it is now (size, modification time) as probed: for files this process
// has just written, closed and committed under their final name (interop/h5_parts.h does it
// for parts and merged outputs), so that reading them back costs no fork.
void MarkH5FileProbed(const std::string& path) noexcept;

}  // namespace dedode::io
