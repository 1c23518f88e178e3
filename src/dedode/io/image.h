// Image input: decoding (JPEG/PNG/... via OpenCV; grey, RGB, RGBA, 8 or 16 bit), resizing
// exactly as PIL's Image.resize(..., BICUBIC) (what the official `read_image` does), and
// ImageNet normalisation into an NCHW float tensor.
//
// Coordinate convention: resizing maps the full image extent [0, W_orig] onto
// [0, W_inf], so normalised keypoints x_n in [-1, 1] (pixel centres at -1 + (2i+1)/W)
// map to original pixels as x = W_orig * (x_n + 1) / 2, where pixel i covers [i, i+1) and
// its centre is i + 0.5 (the official `to_pixel_coords`).
#pragma once

#include <ATen/core/Tensor.h>
#include <opencv2/core/mat.hpp>

#include <string>

namespace dedode::io {

struct ImageReadOptions {
  int min_side = 8;                      // smaller images are refused (one stride-8 cell)
  int64_t max_pixels = 20000LL * 20000;  // larger images are refused before decoding
  int64_t max_pixels_per_byte = 1100;    // declared pixels per file byte above this are refused
                                         // before decoding (deflate's limit is ~1032:1)
  void Check() const;                    // throws std::invalid_argument on a bad option
};

// Decodes `path` into RGB order: CV_8UC3 for 8-bit files, CV_16UC3 for 16-bit ones.
// Grey is replicated to three channels; alpha is dropped. Throws naming the file. The
// size the file's header declares (io/image_header.h; formats it does not know are
// refused) is checked against `options` before decoding, and OpenCV's allocations while
// decoding are capped at 16 bytes per allowed pixel (io/mat_allocation_limit.h).
cv::Mat ReadImageRgb(const std::string& path, const ImageReadOptions& options = {});

// PIL-compatible bicubic resampling (Pillow's Resample.c: separable, antialiased when
// shrinking, horizontal pass then vertical). CV_8UC3 input reproduces PIL's 8-bit
// fixed-point arithmetic bit for bit; CV_16UC3 / CV_32FC3 input is resampled in double
// precision without intermediate rounding and returned as CV_32FC3 in [0, 1].
cv::Mat ResizeBicubicPil(const cv::Mat& rgb, int width, int height);

// (1, 3, H, W) float32 tensor: pixel / max, then (v - mean) / std with the ImageNet
// statistics, computed in double like the official numpy code.
at::Tensor ToNormalizedTensor(const cv::Mat& rgb);

struct ImageSizeOptions {
  int width = 784;           // inference width (official detect_from_path default)
  int height = 784;          // inference height
  bool keep_aspect = false;  // if true: longest side = max(width, height), the other
                             // side follows the aspect ratio, rounded to a multiple of 8
  void Check() const;        // sides in [8, 16384]; throws std::invalid_argument
};

// Inference size for an image of `orig_w` x `orig_h` under `options`.
cv::Size InferenceSize(int orig_w, int orig_h, const ImageSizeOptions& options);

struct PreparedImage {
  at::Tensor tensor;   // (1, 3, H, W) normalised, float32, CPU
  int orig_width = 0;  // size of the file's image
  int orig_height = 0;
  cv::Mat rgb;  // the decoded original (visualisation; the levels of a multi-scale Extract)
};

// Resizes an already decoded RGB image (8/16-bit, or float32 in [0, 1]) to InferenceSize
// and normalises.
PreparedImage PrepareImage(const cv::Mat& rgb, const ImageSizeOptions& size = {});

// Reads, resizes to InferenceSize and normalises.
PreparedImage PrepareImage(const std::string& path, const ImageSizeOptions& size = {},
                           const ImageReadOptions& read = {});

}  // namespace dedode::io
