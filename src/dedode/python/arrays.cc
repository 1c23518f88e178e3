#include "dedode/python/arrays.h"

#include <ATen/ATen.h>
#include <opencv2/imgproc.hpp>

#include <cstring>
#include <stdexcept>
#include <vector>

namespace py = pybind11;

namespace dedode::python {

namespace {

std::string TypeName(const py::handle& h) { return py::str(py::type::of(h).attr("__name__")).cast<std::string>(); }

std::string ShapeText(const py::array& a) {
  std::string s = "(";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

// A contiguous copy of `a` as T (numpy does the cast and the stride walk).
template <typename T>
cv::Mat ContiguousMat(const py::array& a, int rows, int cols, int type) {
  auto c = py::array_t<T, py::array::c_style | py::array::forcecast>::ensure(a);
  if (!c)
    throw py::type_error("image: cannot be read as " +
                         py::str(py::dtype::of<T>().attr("name")).template cast<std::string>());
  return cv::Mat(rows, cols, type, const_cast<void*>(static_cast<const void*>(c.data()))).clone();
}

}  // namespace

cv::Mat NumpyToRgb(const py::handle& image, bool bgr, int min_side) {
  py::array a = py::array::ensure(image);
  if (!a) throw py::type_error("image: expected a file path or a numpy array (H x W [x C]), got " + TypeName(image));
  const py::dtype dt = a.dtype();
  // By kind and size, not by identity with numpy's own dtype objects: an unpickled array
  // (multiprocessing, DataLoader workers) or a big-endian one has an equal dtype that is
  // another object. ContiguousMat's cast brings any byte order to the native one.
  const char kind = dt.attr("kind").cast<std::string>().at(0);
  const py::ssize_t size = dt.itemsize();
  int depth;
  if (kind == 'u' && size == 1)
    depth = CV_8U;
  else if (kind == 'u' && size == 2)
    depth = CV_16U;
  else if (kind == 'f' && (size == 4 || size == 8))
    depth = CV_32F;
  else
    throw py::type_error("image: dtype " + dt.attr("name").cast<std::string>() +
                         " is not supported; use uint8, uint16, or float32 / float64 with values in [0, 1]");
  int channels;
  if (a.ndim() == 2)
    channels = 1;
  else if (a.ndim() == 3 && (a.shape(2) == 1 || a.shape(2) == 3 || a.shape(2) == 4))
    channels = int(a.shape(2));
  else
    throw std::invalid_argument("image: expected H x W, H x W x 1, H x W x 3 or H x W x 4, got shape " + ShapeText(a));
  const int64_t h = a.shape(0), w = a.shape(1);
  if (h < min_side || w < min_side)
    throw std::invalid_argument("image: " + std::to_string(w) + "x" + std::to_string(h) +
                                " is smaller than the minimum side of " + std::to_string(min_side) + " pixels");
  if (h > 1 << 16 || w > 1 << 16)
    throw std::invalid_argument("image: " + std::to_string(w) + "x" + std::to_string(h) + " is too large");
  const int type = CV_MAKETYPE(depth, channels);
  cv::Mat m = depth == CV_8U    ? ContiguousMat<uint8_t>(a, int(h), int(w), type)
              : depth == CV_16U ? ContiguousMat<uint16_t>(a, int(h), int(w), type)
                                : ContiguousMat<float>(a, int(h), int(w), type);
  cv::Point bad;
  if (depth == CV_32F && !cv::checkRange(m, true, &bad, 0.0, 1.0 + 1e-6))
    throw std::invalid_argument("image: float pixel (x " + std::to_string(bad.x) + ", y " + std::to_string(bad.y) +
                                ") is not finite or not in [0, 1] (float images hold values in [0, 1]: 8-bit "
                                "values divided by 255)");
  cv::Mat rgb;
  switch (channels) {
    case 1:
      cv::cvtColor(m, rgb, cv::COLOR_GRAY2RGB);
      break;
    case 3:
      if (bgr)
        cv::cvtColor(m, rgb, cv::COLOR_BGR2RGB);
      else
        rgb = m;
      break;
    default:
      cv::cvtColor(m, rgb, bgr ? cv::COLOR_BGRA2RGB : cv::COLOR_RGBA2RGB);
  }
  return rgb;
}

at::Tensor NumpyToMatrix(const py::handle& array, int64_t cols, const std::string& what, bool finite) {
  py::array any = py::array::ensure(array);
  if (!any) throw py::type_error(what + ": expected a numpy array, got " + TypeName(array));
  auto c = py::array_t<float, py::array::c_style | py::array::forcecast>::ensure(any);
  if (!c)
    throw py::type_error(what + ": dtype " + any.dtype().attr("name").cast<std::string>() +
                         " cannot be read as float32");
  if (c.ndim() != 2 || (cols >= 0 && c.shape(1) != cols))
    throw std::invalid_argument(what + ": expected shape (N, " + (cols >= 0 ? std::to_string(cols) : "D") + "), got " +
                                ShapeText(c));
  at::Tensor t = at::empty({int64_t(c.shape(0)), int64_t(c.shape(1))}, at::kFloat);
  if (t.numel() > 0) std::memcpy(t.data_ptr<float>(), c.data(), size_t(t.numel()) * sizeof(float));
  if (finite && t.numel() > 0 && !at::isfinite(t).all().item<bool>())
    throw std::invalid_argument(what + ": holds NaN or infinite values");
  return t;
}

py::array TensorToNumpy(const at::Tensor& tensor) {
  if (!tensor.defined()) return py::array();
  // Dense layouts with non-negative strides (e.g. channels-last grids) are viewed as they are.
  at::Tensor t = tensor.device().is_cpu() ? tensor : tensor.to(at::kCPU);
  bool viewable = t.is_non_overlapping_and_dense();
  for (int64_t s : t.strides()) viewable = viewable && s >= 0;
  if (!viewable) t = t.contiguous();
  py::dtype dt;
  switch (t.scalar_type()) {
    case at::kFloat:
      dt = py::dtype::of<float>();
      break;
    case at::kDouble:
      dt = py::dtype::of<double>();
      break;
    case at::kLong:
      dt = py::dtype::of<int64_t>();
      break;
    case at::kInt:
      dt = py::dtype::of<int32_t>();
      break;
    case at::kByte:
      dt = py::dtype::of<uint8_t>();
      break;
    default:
      t = t.to(at::kFloat);
      dt = py::dtype::of<float>();
  }
  std::vector<py::ssize_t> shape(t.sizes().begin(), t.sizes().end());
  std::vector<py::ssize_t> strides;
  for (int64_t s : t.strides()) strides.push_back(py::ssize_t(s * int64_t(t.element_size())));
  auto* owner = new at::Tensor(t);
  py::capsule capsule(owner, [](void* p) { delete static_cast<at::Tensor*>(p); });
  return py::array(dt, shape, strides, t.data_ptr(), capsule);
}

py::array RgbToNumpy(const cv::Mat& rgb) {
  if (rgb.channels() != 3) throw std::invalid_argument("RgbToNumpy: expected a 3-channel image");
  const cv::Mat c = rgb.isContinuous() ? rgb : rgb.clone();
  const std::vector<py::ssize_t> shape{c.rows, c.cols, 3};
  py::array out;
  switch (c.depth()) {
    case CV_8U:
      out = py::array_t<uint8_t>(shape);
      break;
    case CV_16U:
      out = py::array_t<uint16_t>(shape);
      break;
    case CV_32F:
      out = py::array_t<float>(shape);
      break;
    default:
      throw std::invalid_argument("RgbToNumpy: unsupported depth");
  }
  std::memcpy(out.mutable_data(), c.data, c.total() * c.elemSize());
  return out;
}

}  // namespace dedode::python
