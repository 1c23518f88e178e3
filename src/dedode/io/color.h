// Decoded OpenCV images (BGR / BGRA / grey, 8 or 16 bit) to the RGB order dedode reads.
#pragma once

#include <opencv2/core.hpp>

#include <string>

namespace dedode::io {

// Grey is replicated to three channels, alpha dropped, the depth kept (CV_8UC3 / CV_16UC3).
// Throws std::runtime_error starting with `where` for other depths or channel counts.
cv::Mat DecodedToRgb(const cv::Mat& image, const std::string& where);

}  // namespace dedode::io
