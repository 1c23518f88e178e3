// MegaDepth depth maps: HDF5 files with a 2-D float dataset "depth" (metres along the
// optical axis, 0 = unknown), as in MegaDepth_v1/<scene>/dense0/depths/*.h5.
#pragma once

#include <opencv2/core/mat.hpp>

#include <string>

namespace dedode::io {

// Reads dataset `dataset` as CV_32F (H x W). Errors name the file and what is wrong
// (missing, not HDF5, no such dataset, not 2-D, absurd size).
cv::Mat ReadDepthH5(const std::string& path, const std::string& dataset = "depth");

// Writes a CV_32F depth map as float32 dataset `dataset` (gzip-free, contiguous).
void WriteDepthH5(const cv::Mat& depth, const std::string& path, const std::string& dataset = "depth");

}  // namespace dedode::io
