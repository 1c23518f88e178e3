// numpy <-> libtorch / OpenCV conversions for the Python module (docs/PYTHON.md).
//
// Images come in as numpy arrays (or anything numpy.asarray takes) of shape H x W (grey),
// H x W x 1, H x W x 3 (RGB, or BGR with bgr=true) or H x W x 4 (alpha dropped), of dtype
// uint8, uint16 or float32 / float64 with values in [0, 1]; any strides. Outputs are numpy
// arrays that own the tensor they view (no copy).
#pragma once

#include <ATen/core/Tensor.h>
#include <opencv2/core/mat.hpp>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <string>

namespace dedode::python {

// A contiguous RGB cv::Mat (CV_8UC3, CV_16UC3 or CV_32FC3) copied from `image`. Throws
// pybind11::type_error for an unsupported dtype, std::invalid_argument for a bad shape,
// a side under `min_side`, or float values outside [0, 1].
cv::Mat NumpyToRgb(const pybind11::handle& image, bool bgr, int min_side = 8);

// (N, cols) float32 tensor copied from an array-like of that shape (`cols` < 0: any
// number of columns); `finite` refuses NaN / inf. `what` names the argument in errors.
at::Tensor NumpyToMatrix(const pybind11::handle& array, int64_t cols, const std::string& what, bool finite = true);

// A numpy view of a CPU tensor (float32, float64, int64, int32 or uint8), which it keeps alive.
pybind11::array TensorToNumpy(const at::Tensor& tensor);

// An H x W x 3 uint8 / uint16 / float32 numpy array of an RGB cv::Mat (copied).
pybind11::array RgbToNumpy(const cv::Mat& rgb);

}  // namespace dedode::python
