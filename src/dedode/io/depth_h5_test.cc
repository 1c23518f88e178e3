#include "dedode/io/depth_h5.h"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "dedode/util/test_util.h"

namespace dedode::io {
namespace {

TEST(DepthH5, RoundTripAndErrors) {
  const std::string dir = test::TempDir();
  cv::Mat d(30, 40, CV_32F);
  cv::randu(d, 0.0f, 10.0f);
  WriteDepthH5(d, dir + "/d.h5");
  const cv::Mat r = ReadDepthH5(dir + "/d.h5");
  EXPECT_EQ(cv::norm(r, d, cv::NORM_INF), 0.0);
  auto expect = [&](const std::string& path, const std::string& needle, const std::string& ds = "depth") {
    SCOPED_TRACE(path);
    test::ExpectError<std::runtime_error>([&] { ReadDepthH5(path, ds); }, {needle.c_str()});
  };
  expect(dir + "/missing.h5", "not found");
  test::WriteBytes(dir + "/text.h5", "not hdf5 at all");
  expect(dir + "/text.h5", "not an HDF5 file");
  expect(dir + "/d.h5", "no dataset 'other'", "other");
  const std::string bytes = test::ReadBytes(dir + "/d.h5");
  test::WriteBytes(dir + "/cut.h5", bytes.substr(0, bytes.size() / 2));
  EXPECT_THROW(ReadDepthH5(dir + "/cut.h5"), std::runtime_error);
}

// A 4.5 KB file found by fuzz_model_files on which libhdf5 1.10 itself crashes (a corrupt
// local heap: it allocates what the heap declares, does not check the failed allocation
// and writes through a null pointer; h5py crashes on it too). The forked metadata probe
// (io/h5_probe.h) refuses it with an error naming the file and the signal; a good file
// still reads, twice (the second open skips the probe).
TEST(DepthH5, AFileThatCrashesLibhdf5IsRefused) {
  const std::string hostile = test::TestData("io/testdata/hostile/local_heap_crash.h5");
  test::ExpectError<std::runtime_error>([&] { ReadDepthH5(hostile); },
                                        {"local_heap_crash.h5", "libhdf5 crashed reading its metadata", "signal"});
  const std::string dir = test::TempDir();
  cv::Mat d(8, 8, CV_32F, cv::Scalar(2.0f));
  WriteDepthH5(d, dir + "/d.h5");
  for (int i = 0; i < 2; ++i) EXPECT_EQ(cv::norm(ReadDepthH5(dir + "/d.h5"), d, cv::NORM_INF), 0.0);
}

}  // namespace
}  // namespace dedode::io
