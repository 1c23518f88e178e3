#include "dedode/io/image.h"

#include "dedode/io/color.h"
#include "dedode/io/image_header.h"
#include "dedode/io/mat_allocation_limit.h"
#include "dedode/util/errors.h"

#include <ATen/ATen.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <vector>

namespace dedode::io {
namespace {

// Pillow's bicubic kernel (a = -0.5), support 2.
double BicubicFilter(double x) {
  constexpr double a = -0.5;
  if (x < 0.0) x = -x;
  if (x < 1.0) return ((a + 2.0) * x - (a + 3.0)) * x * x + 1;
  if (x < 2.0) return (((x - 5) * x + 8) * x - 4) * a;
  return 0.0;
}

struct Coeffs {
  int ksize = 0;
  std::vector<int> xmin, xcount;
  std::vector<double> k;  // out_size * ksize
};

// Pillow's precompute_coeffs for box [0, in_size].
Coeffs PrecomputeCoeffs(int in_size, int out_size) {
  Coeffs c;
  const double scale = double(in_size) / out_size;
  const double filterscale = scale < 1.0 ? 1.0 : scale;
  const double support = 2.0 * filterscale;
  c.ksize = int(std::ceil(support)) * 2 + 1;
  c.xmin.resize(out_size);
  c.xcount.resize(out_size);
  c.k.assign(size_t(out_size) * c.ksize, 0.0);
  for (int xx = 0; xx < out_size; ++xx) {
    const double center = (xx + 0.5) * scale;
    const double ss = 1.0 / filterscale;
    int xmin = int(center - support + 0.5);
    if (xmin < 0) xmin = 0;
    int xmax = int(center + support + 0.5);
    if (xmax > in_size) xmax = in_size;
    xmax -= xmin;
    double* k = &c.k[size_t(xx) * c.ksize];
    double ww = 0.0;
    for (int x = 0; x < xmax; ++x) {
      const double w = BicubicFilter((x + xmin - center + 0.5) * ss);
      k[x] = w;
      ww += w;
    }
    for (int x = 0; x < xmax; ++x)
      if (ww != 0.0) k[x] /= ww;
    c.xmin[xx] = xmin;
    c.xcount[xx] = xmax;
  }
  return c;
}

constexpr int kPrecisionBits = 32 - 8 - 2;

std::vector<int32_t> FixedPoint(const Coeffs& c) {
  std::vector<int32_t> out(c.k.size());
  for (size_t i = 0; i < c.k.size(); ++i)
    out[i] =
        c.k[i] < 0 ? int32_t(-0.5 + c.k[i] * (1 << kPrecisionBits)) : int32_t(0.5 + c.k[i] * (1 << kPrecisionBits));
  return out;
}

inline uint8_t Clip8(int64_t v) {
  if (v >= (int64_t(1) << kPrecisionBits << 8)) return 255;
  if (v <= 0) return 0;
  return uint8_t(v >> kPrecisionBits);
}

// One 8-bit pass along x (horizontal = true) or y, Pillow's fixed-point arithmetic.
cv::Mat Pass8(const cv::Mat& in, int out_len, bool horizontal) {
  const int in_len = horizontal ? in.cols : in.rows;
  const Coeffs c = PrecomputeCoeffs(in_len, out_len);
  const std::vector<int32_t> k = FixedPoint(c);
  cv::Mat out = horizontal ? cv::Mat(in.rows, out_len, CV_8UC3) : cv::Mat(out_len, in.cols, CV_8UC3);
  for (int r = 0; r < out.rows; ++r) {
    uint8_t* o = out.ptr<uint8_t>(r);
    for (int q = 0; q < out.cols; ++q) {
      const int idx = horizontal ? q : r;
      const int32_t* kk = &k[size_t(idx) * c.ksize];
      int64_t s0 = 1 << (kPrecisionBits - 1), s1 = s0, s2 = s0;
      for (int t = 0; t < c.xcount[idx]; ++t) {
        const uint8_t* p =
            horizontal ? in.ptr<uint8_t>(r) + 3 * (c.xmin[idx] + t) : in.ptr<uint8_t>(c.xmin[idx] + t) + 3 * q;
        s0 += int64_t(p[0]) * kk[t];
        s1 += int64_t(p[1]) * kk[t];
        s2 += int64_t(p[2]) * kk[t];
      }
      o[3 * q + 0] = Clip8(s0);
      o[3 * q + 1] = Clip8(s1);
      o[3 * q + 2] = Clip8(s2);
    }
  }
  return out;
}

// One double-precision pass on CV_64FC3.
cv::Mat PassF(const cv::Mat& in, int out_len, bool horizontal) {
  const int in_len = horizontal ? in.cols : in.rows;
  const Coeffs c = PrecomputeCoeffs(in_len, out_len);
  cv::Mat out = horizontal ? cv::Mat(in.rows, out_len, CV_64FC3) : cv::Mat(out_len, in.cols, CV_64FC3);
  for (int r = 0; r < out.rows; ++r) {
    double* o = out.ptr<double>(r);
    for (int q = 0; q < out.cols; ++q) {
      const int idx = horizontal ? q : r;
      const double* kk = &c.k[size_t(idx) * c.ksize];
      double s0 = 0, s1 = 0, s2 = 0;
      for (int t = 0; t < c.xcount[idx]; ++t) {
        const double* p =
            horizontal ? in.ptr<double>(r) + 3 * (c.xmin[idx] + t) : in.ptr<double>(c.xmin[idx] + t) + 3 * q;
        s0 += p[0] * kk[t];
        s1 += p[1] * kk[t];
        s2 += p[2] * kk[t];
      }
      o[3 * q + 0] = s0;
      o[3 * q + 1] = s1;
      o[3 * q + 2] = s2;
    }
  }
  return out;
}

}  // namespace

cv::Mat DecodedToRgb(const cv::Mat& img, const std::string& where) {
  const int depth = img.depth();
  if (depth != CV_8U && depth != CV_16U) {
    throw std::runtime_error(where + ": unsupported pixel depth (only 8- and 16-bit images)");
  }
  cv::Mat rgb;
  switch (img.channels()) {
    case 1:
      cv::cvtColor(img, rgb, cv::COLOR_GRAY2RGB);
      break;
    case 3:
      cv::cvtColor(img, rgb, cv::COLOR_BGR2RGB);
      break;
    case 4:
      cv::cvtColor(img, rgb, cv::COLOR_BGRA2RGB);
      break;
    default:
      throw std::runtime_error(where + ": unsupported channel count " + std::to_string(img.channels()));
  }
  return rgb;
}

cv::Mat ReadImageRgb(const std::string& path, const ImageReadOptions& options) {
  options.Check();
  std::ifstream f(path, std::ios::binary | std::ios::ate);
  if (!f) {
    std::error_code ec;
    if (!std::filesystem::exists(path, ec)) throw FileNotFound(path + ": image file not found");
    throw std::runtime_error(path + ": image file not readable");
  }
  const auto bytes = static_cast<int64_t>(f.tellg());
  if (bytes <= 0) throw std::runtime_error(path + ": image file is empty");
  f.close();
  // Declared size first: refuse absurd images before a decoder allocates their pixels.
  const auto h = ReadImageHeaderFromFile(path, bytes);
  if (!h)
    throw std::runtime_error(path + ": not a decodable image (" + std::to_string(bytes) +
                             " bytes; dedode reads " + kReadableImageFormats + ")");
  // In double: declared sides go up to 2^32 each, their product overflows int64.
  const double pixels = double(h->width) * double(h->height);
  if (pixels > double(options.max_pixels))
    throw std::runtime_error(path + ": " + h->format + " header declares " + std::to_string(h->width) + "x" +
                             std::to_string(h->height) + " pixels, above the limit of " +
                             std::to_string(options.max_pixels));
  const double per_byte_bound = double(options.max_pixels_per_byte) * double(bytes) + 65536.0;
  if (pixels > per_byte_bound)
    throw std::runtime_error(path + ": " + h->format + " header declares " + std::to_string(h->width) + "x" +
                             std::to_string(h->height) + " pixels in a file of only " + std::to_string(bytes) +
                             " bytes (truncated or hostile)");
  if (h->work_pixels > double(options.max_pixels) || h->work_pixels > per_byte_bound)
    throw std::runtime_error(path + ": " + h->format + " header declares a decoding buffer of " +
                             std::to_string(int64_t(std::min(h->work_pixels, 1e18))) + " pixels (tile or strip) for a " +
                             std::to_string(h->width) + "x" + std::to_string(h->height) + " image in a file of " +
                             std::to_string(bytes) + " bytes (hostile or corrupt)");
  if (h->width < options.min_side || h->height < options.min_side)
    throw std::runtime_error(path + ": image is " + std::to_string(h->width) + "x" + std::to_string(h->height) +
                             ", smaller than the minimum side of " + std::to_string(options.min_side) + " pixels");
  // The net under the header checks: the decoder's own header (which we may read
  // differently) cannot make OpenCV allocate more than the bounds allow, 16 bytes (four
  // 32-bit channels) per pixel.
  const double max_bytes = std::min(16.0 * std::min(double(options.max_pixels), per_byte_bound), 1e18);
  cv::Mat img;
  {
    ScopedMatAllocationLimit limit{size_t(max_bytes)};
    try {
      img = cv::imread(path, cv::IMREAD_UNCHANGED);
    } catch (const cv::Exception& e) {
      if (limit.refused_bytes() == 0) throw std::runtime_error(path + ": decoding failed: " + e.err);
    }
    if (limit.refused_bytes() > 0)
      throw std::runtime_error(path + ": the " + h->format + " decoder asked for " +
                               std::to_string(int64_t(std::min(limit.refused_bytes(), 1e18))) + " bytes, above the " +
                               std::to_string(int64_t(max_bytes)) + " that a " + std::to_string(bytes) +
                               "-byte file may decode to (hostile or corrupt)");
  }
  if (img.empty()) throw std::runtime_error(path + ": not a decodable image (" + std::to_string(bytes) + " bytes)");
  if (int64_t(img.cols) * img.rows > options.max_pixels)
    throw std::runtime_error(path + ": image of " + std::to_string(img.cols) + "x" + std::to_string(img.rows) +
                             " exceeds the limit of " + std::to_string(options.max_pixels) + " pixels");
  if (img.cols < options.min_side || img.rows < options.min_side)
    throw std::runtime_error(path + ": image is " + std::to_string(img.cols) + "x" + std::to_string(img.rows) +
                             ", smaller than the minimum side of " + std::to_string(options.min_side) + " pixels");
  return DecodedToRgb(img, path);
}

cv::Mat ResizeBicubicPil(const cv::Mat& rgb, int width, int height) {
  if (rgb.empty() || rgb.channels() != 3) throw std::invalid_argument("ResizeBicubicPil: expected a 3-channel image");
  if (width <= 0 || height <= 0)
    throw std::invalid_argument("ResizeBicubicPil: target size must be positive, got " + std::to_string(width) + "x" +
                                std::to_string(height));
  if (rgb.depth() == CV_8U) {
    cv::Mat x = rgb.isContinuous() ? rgb : rgb.clone();
    if (width != x.cols) x = Pass8(x, width, true);
    if (height != x.rows) x = Pass8(x, height, false);
    return x;
  }
  cv::Mat x;
  const double scale = rgb.depth() == CV_16U ? 1.0 / 65535.0 : 1.0;
  rgb.convertTo(x, CV_64FC3, scale);
  if (width != x.cols) x = PassF(x, width, true);
  if (height != x.rows) x = PassF(x, height, false);
  cv::Mat out;
  x.convertTo(out, CV_32FC3);
  return out;
}

at::Tensor ToNormalizedTensor(const cv::Mat& rgb) {
  if (rgb.empty() || rgb.channels() != 3) throw std::invalid_argument("ToNormalizedTensor: expected a 3-channel image");
  const double mean[3] = {0.485, 0.456, 0.406};
  const double stdv[3] = {0.229, 0.224, 0.225};
  const int H = rgb.rows, W = rgb.cols;
  at::Tensor t = at::empty({1, 3, H, W}, at::kFloat);
  float* out = t.data_ptr<float>();
  const size_t plane = size_t(H) * W;
  for (int y = 0; y < H; ++y) {
    for (int x = 0; x < W; ++x) {
      for (int c = 0; c < 3; ++c) {
        double v;
        switch (rgb.depth()) {
          case CV_8U:
            v = rgb.ptr<uint8_t>(y)[3 * x + c] / 255.0;
            break;
          case CV_16U:
            v = rgb.ptr<uint16_t>(y)[3 * x + c] / 65535.0;
            break;
          case CV_32F:
            v = rgb.ptr<float>(y)[3 * x + c];
            break;
          default:
            throw std::invalid_argument("ToNormalizedTensor: unsupported depth");
        }
        out[c * plane + size_t(y) * W + x] = float((v - mean[c]) / stdv[c]);
      }
    }
  }
  return t;
}

void ImageReadOptions::Check() const {
  if (min_side < 1)
    throw std::invalid_argument("ImageReadOptions: min_side must be >= 1, got " + std::to_string(min_side));
  if (max_pixels < 1) throw std::invalid_argument("ImageReadOptions: max_pixels must be >= 1");
  if (max_pixels_per_byte < 1) throw std::invalid_argument("ImageReadOptions: max_pixels_per_byte must be >= 1");
}

void ImageSizeOptions::Check() const {
  if (width < 8 || height < 8 || width > 16384 || height > 16384)
    throw std::invalid_argument("inference size sides must be in [8, 16384], got " + std::to_string(width) + "x" +
                                std::to_string(height));
}

cv::Size InferenceSize(int orig_w, int orig_h, const ImageSizeOptions& o) {
  o.Check();
  if (!o.keep_aspect) return {o.width, o.height};
  const int side = std::max(o.width, o.height);
  auto round8 = [](double v) { return std::max(8, int(std::lround(v / 8.0)) * 8); };
  if (orig_w >= orig_h) return {round8(side), round8(double(side) * orig_h / orig_w)};
  return {round8(double(side) * orig_w / orig_h), round8(side)};
}

PreparedImage PrepareImage(const std::string& path, const ImageSizeOptions& size, const ImageReadOptions& read) {
  return PrepareImage(ReadImageRgb(path, read), size);
}

PreparedImage PrepareImage(const cv::Mat& rgb, const ImageSizeOptions& size) {
  if (rgb.empty() || rgb.channels() != 3 || (rgb.depth() != CV_8U && rgb.depth() != CV_16U && rgb.depth() != CV_32F))
    throw std::invalid_argument("PrepareImage: expected an 8-bit, 16-bit or float32 RGB image");
  if (rgb.depth() == CV_32F) {
    cv::Point at;
    if (!cv::checkRange(rgb, true, &at, 0.0, 1.0 + 1e-6))
      throw std::invalid_argument("PrepareImage: float images must hold values in [0, 1] (pixel / max); pixel (" +
                                  std::to_string(at.x) + ", " + std::to_string(at.y) + ") is outside or not finite");
  }
  PreparedImage p;
  p.rgb = rgb;
  p.orig_width = p.rgb.cols;
  p.orig_height = p.rgb.rows;
  const cv::Size s = InferenceSize(p.rgb.cols, p.rgb.rows, size);
  p.tensor = ToNormalizedTensor(ResizeBicubicPil(p.rgb, s.width, s.height));
  return p;
}

}  // namespace dedode::io
