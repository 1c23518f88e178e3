#include "dedode/io/image.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "dedode/io/npy.h"
#include "dedode/util/errors.h"
#include "dedode/util/test_util.h"

namespace dedode::io {
namespace {

// The official fixtures were made with PIL: Image.open(im).resize((320, 256)) (bicubic),
// /255, ImageNet normalisation. Our decoder + resampler must reproduce them.
TEST(ImageShared, MatchesOfficialPilPreprocessing) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  for (const char* name : {"A", "B"}) {
    const cv::Mat rgb = ReadImageRgb(test::Reference(std::string("im_") + name + ".jpg"));
    const at::Tensor ours = ToNormalizedTensor(ResizeBicubicPil(rgb, 320, 256));
    const at::Tensor ref = ReadNpy(test::Reference(std::string("input_") + name + ".npy"));
    ASSERT_EQ(ours.sizes(), ref.sizes());
    // One 8-bit level is 1/255/0.225 = 0.0174 after normalisation: demand far less.
    const double err = test::MaxAbsDiff(ours, ref);
    EXPECT_LT(err, 1e-5) << name << ": PIL-compatible resize differs (max abs " << err << ")";
    std::cout << "[parity] preprocessing im_" << name << ": max abs error " << err << "\n";
  }
}

TEST(Image, ChannelLayoutsAndDepths) {
  const std::string dir = test::TempDir();
  cv::Mat bgr(40, 60, CV_8UC3);
  cv::randu(bgr, 0, 256);
  cv::imwrite(dir + "/rgb.png", bgr);
  cv::Mat grey;
  cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
  cv::imwrite(dir + "/grey.png", grey);
  cv::Mat bgra;
  cv::cvtColor(bgr, bgra, cv::COLOR_BGR2BGRA);
  cv::imwrite(dir + "/rgba.png", bgra);
  cv::Mat b16;
  bgr.convertTo(b16, CV_16UC3, 257.0);
  cv::imwrite(dir + "/rgb16.png", b16);

  const cv::Mat rgb = ReadImageRgb(dir + "/rgb.png");
  ASSERT_EQ(rgb.type(), CV_8UC3);
  EXPECT_EQ(rgb.at<cv::Vec3b>(3, 7)[0], bgr.at<cv::Vec3b>(3, 7)[2]);  // R first
  const cv::Mat g = ReadImageRgb(dir + "/grey.png");
  EXPECT_EQ(g.type(), CV_8UC3);
  EXPECT_EQ(g.at<cv::Vec3b>(5, 5)[0], g.at<cv::Vec3b>(5, 5)[2]);
  const cv::Mat a = ReadImageRgb(dir + "/rgba.png");
  EXPECT_EQ(cv::norm(a, rgb, cv::NORM_INF), 0.0);
  const cv::Mat h = ReadImageRgb(dir + "/rgb16.png");
  ASSERT_EQ(h.type(), CV_16UC3);
  // 16-bit data (v * 257) normalises to exactly the 8-bit values.
  EXPECT_LT(test::MaxAbsDiff(ToNormalizedTensor(h), ToNormalizedTensor(rgb)), 1e-6);
  // Resizing the 16-bit image (double precision) stays within PIL's 8-bit rounding.
  EXPECT_LT(test::MaxAbsDiff(ToNormalizedTensor(ResizeBicubicPil(h, 24, 16)),
                             ToNormalizedTensor(ResizeBicubicPil(rgb, 24, 16))),
            1.01 / 255 / 0.224);
}

// Float images in [0, 1] (the Python module's float arrays) resize like 16-bit ones;
// values outside [0, 1] or not finite are refused with the pixel named.
TEST(Image, FloatImagesInUnitRange) {
  cv::Mat u16(40, 48, CV_16UC3);
  cv::randu(u16, 0, 65536);
  cv::Mat f;
  u16.convertTo(f, CV_32FC3, 1.0 / 65535);
  const PreparedImage a = PrepareImage(u16, {32, 24}), b = PrepareImage(f, {32, 24});
  EXPECT_EQ(b.orig_width, 48);
  EXPECT_LT((a.tensor - b.tensor).abs().max().item<double>(), 1e-5);
  f.at<cv::Vec3f>(3, 5)[1] = 255.0f;
  test::ExpectError<std::invalid_argument>([&] { PrepareImage(f, {32, 24}); }, {"[0, 1]", "(5, 3)"});
  f.at<cv::Vec3f>(3, 5)[1] = std::nanf("");
  test::ExpectError<std::invalid_argument>([&] { PrepareImage(f, {32, 24}); }, {"not finite"});
}

TEST(Image, ResizeIdentityAndConstant) {
  cv::Mat c(30, 50, CV_8UC3, cv::Scalar(10, 200, 77));
  const cv::Mat r = ResizeBicubicPil(c, 17, 64);
  ASSERT_EQ(r.size(), cv::Size(17, 64));
  EXPECT_EQ(cv::norm(r, cv::Mat(64, 17, CV_8UC3, cv::Scalar(10, 200, 77)), cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(ResizeBicubicPil(c, 50, 30), c, cv::NORM_INF), 0.0);
  EXPECT_THROW(ResizeBicubicPil(c, 0, 10), std::invalid_argument);
}

TEST(Image, InferenceSizes) {
  ImageSizeOptions o;
  EXPECT_EQ(InferenceSize(1000, 500, o), cv::Size(784, 784));
  o.keep_aspect = true;
  EXPECT_EQ(InferenceSize(1000, 500, o), cv::Size(784, 392));
  EXPECT_EQ(InferenceSize(480, 640, o), cv::Size(592, 784));  // 588 -> 592 (multiple of 8)
  EXPECT_EQ(InferenceSize(10000, 10, o), cv::Size(784, 8));
}

TEST(ImageShared, BadFilesGiveClearErrors) {
  DEDODE_REQUIRE_SHARED("fixtures/reference");
  const std::string dir = test::TempDir();
  auto expect = [&](const std::string& path, const std::string& needle) {
    SCOPED_TRACE(path);
    test::ExpectError<std::runtime_error>([&] { ReadImageRgb(path); }, {needle.c_str(), path.c_str()});
  };
  expect(dir + "/missing.jpg", "not found");
  EXPECT_THROW(ReadImageRgb(dir + "/missing.jpg"), FileNotFound);  // Python: FileNotFoundError
  test::WriteBytes(dir + "/empty.jpg", "");
  expect(dir + "/empty.jpg", "empty");
  test::WriteBytes(dir + "/text.jpg", "this is not an image");
  expect(dir + "/text.jpg", "not a decodable image");
  cv::imwrite(dir + "/tiny.png", cv::Mat(1, 1, CV_8UC3, cv::Scalar(1, 2, 3)));
  expect(dir + "/tiny.png", "smaller than the minimum");
  // A JPEG cut to 200 or 1500 bytes: refused from its header (1600x1185 pixels cannot be
  // coded in so few bytes) before the decoder runs.
  const std::string jpg = test::ReadBytes(test::Reference("im_A.jpg"));
  test::WriteBytes(dir + "/cut.jpg", jpg.substr(0, 200));
  expect(dir + "/cut.jpg", "in a file of only 200 bytes");
  test::WriteBytes(dir + "/header_only.jpg", jpg.substr(0, 1500));
  expect(dir + "/header_only.jpg", "truncated or hostile");
}

}  // namespace
}  // namespace dedode::io
