#include "dedode/eval/homography_pairs.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <stdexcept>

#include "dedode/io/image.h"

namespace dedode::eval {

void SyntheticPairOptions::Check() const {
  if (max_side < 16 || max_side > 16384)
    throw std::invalid_argument("SyntheticPairOptions: max_side must be in [16, 16384]");
  if (!(max_corner_shift >= 0 && max_corner_shift < 0.5))
    throw std::invalid_argument("SyntheticPairOptions: max_corner_shift must be in [0, 0.5)");
  if (!(max_rotation_deg >= 0 && max_rotation_deg <= 180))
    throw std::invalid_argument("SyntheticPairOptions: max_rotation_deg must be in [0, 180]");
  if (!(min_scale > 0) || !(max_scale >= min_scale))
    throw std::invalid_argument("SyntheticPairOptions: scales must satisfy 0 < min_scale <= max_scale");
  if (!(max_zoom > 1 && max_zoom <= 16))
    throw std::invalid_argument("SyntheticPairOptions: max_zoom must be in (1, 16], got " + std::to_string(max_zoom));
}

cv::Matx33d ReadHomography(const std::string& path) {
  const std::string ext = path.size() > 4 ? path.substr(path.find_last_of('.') + 1) : "";
  cv::Matx33d H;
  if (ext == "xml" || ext == "yml" || ext == "yaml") {
    cv::FileStorage fs;
    try {
      fs.open(path, cv::FileStorage::READ);
    } catch (const cv::Exception& e) {
      throw std::runtime_error(path + ": cannot parse OpenCV FileStorage: " + e.what());
    }
    if (!fs.isOpened()) throw std::runtime_error(path + ": cannot open homography file");
    cv::Mat m;
    for (auto it = fs.root().begin(); it != fs.root().end(); ++it) {
      if ((*it).isMap() || (*it).isSeq()) {
        (*it) >> m;
        if (!m.empty()) break;
      }
    }
    if (m.empty() || m.rows != 3 || m.cols != 3)
      throw std::runtime_error(path + ": no 3x3 matrix found in the FileStorage file");
    m.convertTo(m, CV_64F);
    H = cv::Matx33d(m);
  } else {
    std::ifstream in(path);
    if (!in) throw std::runtime_error(path + ": cannot open homography file");
    for (int k = 0; k < 9; ++k)
      if (!(in >> H.val[k])) throw std::runtime_error(path + ": expected 9 numbers (a 3x3 homography)");
  }
  for (double v : H.val)
    if (!std::isfinite(v)) throw std::runtime_error(path + ": non-finite homography entry");
  if (std::abs(cv::determinant(H)) < 1e-12) throw std::runtime_error(path + ": singular homography");
  return H;
}

std::vector<HomographyPair> SyntheticHomographyPairs(const std::vector<std::string>& photos, int num_pairs,
                                                     uint64_t seed, const SyntheticPairOptions& o) {
  o.Check();
  if (photos.empty()) throw std::invalid_argument("SyntheticHomographyPairs: no photos");
  if (num_pairs <= 0) throw std::invalid_argument("SyntheticHomographyPairs: num_pairs must be positive");
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1), u01(0, 1);
  std::vector<HomographyPair> out;
  for (int n = 0; n < num_pairs; ++n) {
    const std::string& path = photos[size_t(n) % photos.size()];
    cv::Mat rgb = io::ReadImageRgb(path);
    if (rgb.depth() != CV_8U) rgb.convertTo(rgb, CV_8U, 1.0 / 257);
    const double s = double(o.max_side) / std::max(rgb.cols, rgb.rows);
    cv::Mat im0;
    cv::resize(rgb, im0, cv::Size(), s, s, cv::INTER_AREA);
    if (o.full_rotation) {  // a square keeps the inscribed disc in view at every angle
      const int side = std::min(im0.cols, im0.rows);
      im0 = im0(cv::Rect((im0.cols - side) / 2, (im0.rows - side) / 2, side, side)).clone();
    }
    const double W = im0.cols, H = im0.rows;
    // Similarity about the centre, then a random perspective of the corners.
    const double angle = o.full_rotation ? 360 * u01(rng) : o.max_rotation_deg * u(rng);
    double scale = o.min_scale + (o.max_scale - o.min_scale) * u01(rng);
    if (o.zoom_benchmark) {
      scale = std::pow(o.max_zoom, u01(rng));
      if (u01(rng) < 0.5) scale = 1 / scale;
    }
    cv::Mat S = cv::getRotationMatrix2D(cv::Point2f(float(W / 2), float(H / 2)), angle, scale);
    cv::Matx33d Hs(S.at<double>(0, 0), S.at<double>(0, 1), S.at<double>(0, 2), S.at<double>(1, 0), S.at<double>(1, 1),
                   S.at<double>(1, 2), 0, 0, 1);
    std::vector<cv::Point2f> src{{0, 0}, {float(W), 0}, {float(W), float(H)}, {0, float(H)}}, dst;
    for (const auto& c : src)
      dst.emplace_back(float(c.x + o.max_corner_shift * W * u(rng)), float(c.y + o.max_corner_shift * H * u(rng)));
    const cv::Matx33d Hp(cv::getPerspectiveTransform(src, dst));
    HomographyPair p;
    p.name = std::filesystem::path(path).filename().string() + "#" + std::to_string(n);
    p.image0 = im0;
    p.H = Hp * Hs;
    p.rotation_deg = angle;
    p.zoom = scale;
    cv::warpPerspective(im0, p.image1, cv::Mat(p.H), im0.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    if (o.photometric) {
      cv::Mat f;
      p.image1.convertTo(f, CV_32F, 1.0 / 255);
      const double gamma = std::exp(0.3 * u(rng)), contrast = 1 + 0.25 * u(rng), bright = 0.1 * u(rng);
      cv::pow(f, gamma, f);
      f = f * contrast + bright;
      cv::Mat noise(f.size(), f.type());
      cv::RNG cvrng(seed * 7919 + uint64_t(n));
      cvrng.fill(noise, cv::RNG::NORMAL, 0, 0.01);
      f += noise;
      f.convertTo(p.image1, CV_8U, 255);
    }
    out.push_back(std::move(p));
  }
  return out;
}

}  // namespace dedode::eval
