#include "dedode/io/mat_allocation_limit.h"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <thread>

#include "dedode/util/test_util.h"

namespace dedode::io {
namespace {

TEST(MatAllocationLimit, RefusesLargeMatsOnItsThreadOnly) {
  EXPECT_EQ(MatAllocationLimit(), 0u);
  {
    ScopedMatAllocationLimit limit(1000);
    EXPECT_EQ(MatAllocationLimit(), 1000u);
    EXPECT_NO_THROW(cv::Mat(10, 10, CV_8UC3));  // 300 bytes
    EXPECT_EQ(limit.refused_bytes(), 0.0);
    EXPECT_THROW(cv::Mat(100, 100, CV_8UC3), cv::Exception);
    EXPECT_EQ(limit.refused_bytes(), 30000.0);
    // Sides whose product overflows 32 bits are refused too, not wrapped.
    EXPECT_THROW(cv::Mat(1 << 20, 1 << 20, CV_8UC1), cv::Exception);
    {
      ScopedMatAllocationLimit inner(1 << 20);  // the outer, tighter limit stays
      EXPECT_EQ(MatAllocationLimit(), 1000u);
    }
    EXPECT_EQ(MatAllocationLimit(), 1000u);
    // Another thread has no limit.
    bool ok = false;
    std::thread([&] {
      cv::Mat big(1000, 1000, CV_8UC3);
      ok = !big.empty();
    }).join();
    EXPECT_TRUE(ok);
    // Wrapping existing memory allocates nothing.
    std::vector<uint8_t> buffer(100 * 100 * 3);
    EXPECT_NO_THROW(cv::Mat(100, 100, CV_8UC3, buffer.data()));
  }
  EXPECT_EQ(MatAllocationLimit(), 0u);
  EXPECT_NO_THROW(cv::Mat(100, 100, CV_8UC3));
}

// cv::imread creates its output Mat from the decoder's header before reading any pixel:
// under the limit that allocation is refused.
TEST(MatAllocationLimit, BoundsCvImread) {
  const std::string path = test::TempDir() + "/a.png";
  ASSERT_TRUE(cv::imwrite(path, cv::Mat(100, 100, CV_8UC3, cv::Scalar(1, 2, 3))));
  ScopedMatAllocationLimit limit(10000);
  EXPECT_THROW(cv::imread(path, cv::IMREAD_UNCHANGED), cv::Exception);
  EXPECT_EQ(limit.refused_bytes(), 30000.0);
  ScopedMatAllocationLimit looser(40000);  // tighter one still applies
  EXPECT_THROW(cv::imread(path, cv::IMREAD_UNCHANGED), cv::Exception);
}

}  // namespace
}  // namespace dedode::io
