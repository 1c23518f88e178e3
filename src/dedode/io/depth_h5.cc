#include "dedode/io/depth_h5.h"

#include <hdf5.h>

#include <filesystem>
#include <stdexcept>

namespace dedode::io {
namespace {

// Closes an HDF5 handle on scope exit.
struct H5Handle {
  hid_t id = -1;
  herr_t (*close)(hid_t) = nullptr;
  ~H5Handle() {
    if (id >= 0 && close) close(id);
  }
};

// HDF5 prints error stacks by default; we report errors ourselves.
void SilenceHdf5() {
  static const bool done = [] {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    return true;
  }();
  (void)done;
}

}  // namespace

cv::Mat ReadDepthH5(const std::string& path, const std::string& dataset) {
  SilenceHdf5();
  if (!std::filesystem::is_regular_file(path)) throw std::runtime_error(path + ": depth file not found");
  if (H5Fis_hdf5(path.c_str()) <= 0) throw std::runtime_error(path + ": not an HDF5 file");
  H5Handle file{H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose};
  if (file.id < 0) throw std::runtime_error(path + ": cannot open HDF5 file");
  if (H5Lexists(file.id, dataset.c_str(), H5P_DEFAULT) <= 0)
    throw std::runtime_error(path + ": no dataset '" + dataset + "'");
  H5Handle ds{H5Dopen2(file.id, dataset.c_str(), H5P_DEFAULT), H5Dclose};
  if (ds.id < 0) throw std::runtime_error(path + ": cannot open dataset '" + dataset + "'");
  H5Handle space{H5Dget_space(ds.id), H5Sclose};
  const int rank = H5Sget_simple_extent_ndims(space.id);
  if (rank != 2)
    throw std::runtime_error(path + ": dataset '" + dataset + "' has rank " + std::to_string(rank) + ", expected 2");
  hsize_t dims[2];
  H5Sget_simple_extent_dims(space.id, dims, nullptr);
  if (dims[0] == 0 || dims[1] == 0 || dims[0] > 32768 || dims[1] > 32768)
    throw std::runtime_error(path + ": depth size " + std::to_string(dims[1]) + "x" + std::to_string(dims[0]) +
                             " is out of range");
  // Bounded allocation: a compressed dataset may declare far more than the file holds.
  const uint64_t bytes = uint64_t(dims[0]) * dims[1] * sizeof(float);
  const uint64_t bound = 16 * std::filesystem::file_size(path) + (uint64_t(64) << 20);
  if (bytes > bound)
    throw std::runtime_error(path + ": depth " + std::to_string(dims[1]) + "x" + std::to_string(dims[0]) + " needs " +
                             std::to_string(bytes) +
                             " bytes, more than 16 x the file + 64 MiB: refused as an "
                             "allocation-amplifying file");
  H5Handle type{H5Dget_type(ds.id), H5Tclose};
  if (H5Tget_class(type.id) != H5T_FLOAT && H5Tget_class(type.id) != H5T_INTEGER)
    throw std::runtime_error(path + ": dataset '" + dataset + "' is not numeric");
  cv::Mat depth(static_cast<int>(dims[0]), static_cast<int>(dims[1]), CV_32F);
  if (H5Dread(ds.id, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, depth.ptr<float>()) < 0)
    throw std::runtime_error(path + ": reading dataset '" + dataset + "' failed (corrupt file?)");
  return depth;
}

void WriteDepthH5(const cv::Mat& depth, const std::string& path, const std::string& dataset) {
  SilenceHdf5();
  if (depth.empty() || depth.type() != CV_32F) throw std::invalid_argument("WriteDepthH5: expected a CV_32F map");
  const cv::Mat d = depth.isContinuous() ? depth : depth.clone();
  H5Handle file{H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose};
  if (file.id < 0) throw std::runtime_error(path + ": cannot create HDF5 file");
  const hsize_t dims[2] = {hsize_t(d.rows), hsize_t(d.cols)};
  H5Handle space{H5Screate_simple(2, dims, nullptr), H5Sclose};
  H5Handle ds{H5Dcreate2(file.id, dataset.c_str(), H5T_IEEE_F32LE, space.id, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT),
              H5Dclose};
  if (ds.id < 0 || H5Dwrite(ds.id, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, d.ptr<float>()) < 0)
    throw std::runtime_error(path + ": writing dataset '" + dataset + "' failed");
}

}  // namespace dedode::io
