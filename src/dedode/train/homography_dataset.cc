#include "dedode/train/homography_dataset.h"

#include <ATen/ATen.h>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <numeric>
#include <random>
#include <stdexcept>

#include "dedode/io/image_list.h"
#include "dedode/io/image.h"

namespace dedode::train {
namespace {

cv::Matx33d Translate(double tx, double ty) { return {1, 0, tx, 0, 1, ty, 0, 0, 1}; }

// A map of continuous pixel coordinates (centre i + 0.5) as OpenCV's warpPerspective
// expects it (centre i).
cv::Matx33d ToOpenCvPixels(const cv::Matx33d& M) { return Translate(-0.5, -0.5) * M * Translate(0.5, 0.5); }

// Rotation by `deg` degrees counter-clockwise on screen about the centre of a W x H view,
// in continuous pixel coordinates: p -> c + R (p - c), R = [[cos, sin], [-sin, cos]].
cv::Matx33d RotationAbout(double deg, int W, int H) {
  const double t = deg * M_PI / 180, c = std::cos(t), s = std::sin(t);
  return Translate(W / 2.0, H / 2.0) * cv::Matx33d(c, s, 0, -s, c, 0, 0, 0, 1) * Translate(-W / 2.0, -H / 2.0);
}

cv::Point2d Apply(const cv::Matx33d& H, double x, double y) {
  const cv::Vec3d p = H * cv::Vec3d(x, y, 1);
  return {p[0] / p[2], p[1] / p[2]};
}

// Random homography of a width x height view about its centre (see the header).
cv::Matx33d SampleWarp(const HomographyDatasetOptions& o, double amplitude, int W, int H, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-1, 1), u01(0, 1);
  const double angle = amplitude * o.max_rotation_deg * u(rng) * M_PI / 180;
  const double log_lo = std::log(o.min_scale), log_hi = std::log(o.max_scale);
  const double scale = std::exp(amplitude * (log_lo + (log_hi - log_lo) * u01(rng)));
  const double c = std::cos(angle) * scale, s = std::sin(angle) * scale;
  const cv::Matx33d R(c, -s, 0, s, c, 0, 0, 0, 1);
  const double tx = amplitude * o.max_translation * W * u(rng), ty = amplitude * o.max_translation * H * u(rng);
  const cv::Matx33d similarity = Translate(W / 2.0 + tx, H / 2.0 + ty) * R * Translate(-W / 2.0, -H / 2.0);
  std::vector<cv::Point2f> src{{0, 0}, {float(W), 0}, {float(W), float(H)}, {0, float(H)}}, dst;
  for (const auto& p : src)
    dst.emplace_back(float(p.x + amplitude * o.max_corner_shift * W * u(rng)),
                     float(p.y + amplitude * o.max_corner_shift * H * u(rng)));
  const cv::Matx33d perspective(cv::getPerspectiveTransform(src, dst));
  return perspective * similarity;
}

// Brightness, contrast, gamma, blur and noise on an 8-bit RGB view.
cv::Mat Photometric(const cv::Mat& rgb, const HomographyDatasetOptions& o, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(-1, 1), u01(0, 1);
  cv::Mat f;
  rgb.convertTo(f, CV_32F, 1.0 / 255);
  cv::pow(f, std::exp(o.gamma * u(rng)), f);
  const cv::Scalar mean = cv::mean(f);
  const double contrast = 1 + o.contrast * u(rng), bright = o.brightness * u(rng);
  f = (f - mean) * contrast + mean + cv::Scalar::all(bright);
  if (u01(rng) < o.blur_probability) {
    const double sigma = 0.3 + (o.max_blur_sigma - 0.3) * u01(rng);
    cv::GaussianBlur(f, f, cv::Size(0, 0), sigma);
  }
  if (o.noise_std > 0) {
    cv::Mat noise(f.size(), f.type());
    cv::RNG cvrng(rng());
    cvrng.fill(noise, cv::RNG::NORMAL, 0, o.noise_std);
    f += noise;
  }
  cv::Mat out;
  f.convertTo(out, CV_8U, 255);  // saturating
  return out;
}

// SIFT keypoints in continuous pixel coordinates.
std::vector<cv::Point2d> Sift(const cv::Mat& rgb, int64_t max_points) {
  cv::Mat grey;
  cv::cvtColor(rgb, grey, cv::COLOR_RGB2GRAY);
  std::vector<cv::KeyPoint> kps;
  cv::SIFT::create(int(max_points))->detect(grey, kps);
  std::vector<cv::Point2d> out;
  out.reserve(kps.size());
  for (const auto& k : kps) out.emplace_back(k.pt.x + 0.5, k.pt.y + 0.5);
  return out;
}

// Points of `a` whose image under H has a point of `b` within r, as a (max_points, 2)
// tensor padded with -1.
at::Tensor Repeatable(const std::vector<cv::Point2d>& a, const std::vector<cv::Point2d>& b, const cv::Matx33d& H,
                      double r, int64_t max_points) {
  at::Tensor out = at::full({max_points, 2}, -1.0f);
  auto acc = out.accessor<float, 2>();
  int64_t n = 0;
  const double r2 = r * r;
  for (const auto& p : a) {
    if (n == max_points) break;
    const cv::Point2d q = Apply(H, p.x, p.y);
    bool hit = false;
    for (const auto& c : b) {
      const double dx = c.x - q.x, dy = c.y - q.y;
      if (dx * dx + dy * dy <= r2) {
        hit = true;
        break;
      }
    }
    if (!hit) continue;
    acc[n][0] = float(p.x);
    acc[n][1] = float(p.y);
    ++n;
  }
  return out;
}

}  // namespace

void HomographyDatasetOptions::Check() const {
  if (photos_dir.empty()) throw std::invalid_argument("homography data: photos_dir is empty");
  if (split != "train" && split != "test" && split != "all")
    throw std::invalid_argument("homography data: split must be train, test or all, got '" + split + "'");
  if (test_every < 0) throw std::invalid_argument("homography data: test_every must be >= 0");
  if (width < 16 || height < 16 || width % 8 || height % 8)
    throw std::invalid_argument("homography data: width and height must be multiples of 8 and >= 16, got " +
                                std::to_string(width) + "x" + std::to_string(height));
  if (augment.rotate && width != height)
    throw std::invalid_argument("homography data: quarter-turn rotations need a square size (width == height)");
  if (cache_side < std::max(width, height))
    throw std::invalid_argument("homography data: cache_side must be >= the training size");
  if (!(crop_min > 0) || !(crop_max <= 1) || crop_min > crop_max)
    throw std::invalid_argument("homography data: need 0 < crop_min <= crop_max <= 1");
  if (!(min_scale > 0) || min_scale > max_scale)
    throw std::invalid_argument("homography data: need 0 < min_scale <= max_scale");
  for (double v : {max_rotation_deg, max_translation, max_corner_shift, brightness, contrast, gamma, noise_std})
    if (!(v >= 0)) throw std::invalid_argument("homography data: ranges must be >= 0");
  if (!(view_rotation_deg >= 0 && view_rotation_deg <= 180))
    throw std::invalid_argument("homography data: view_rotation_deg must be in [0, 180]");
  if (!(blur_probability >= 0 && blur_probability <= 1) || !(max_blur_sigma >= 0.3))
    throw std::invalid_argument("homography data: blur_probability in [0, 1] and max_blur_sigma >= 0.3");
  if (max_detections < 1 || !(repeat_px > 0))
    throw std::invalid_argument("homography data: max_detections >= 1 and repeat_px > 0");
}

HomographyDataset::HomographyDataset(const HomographyDatasetOptions& o) : options_(o) {
  o.Check();
  const std::vector<std::string> all = io::ListPhotos(o.photos_dir);
  for (size_t k = 0; k < all.size(); ++k) {
    const bool test = o.test_every > 0 && k % size_t(o.test_every) == size_t(o.test_every) - 1;
    if (o.split == "all" || (o.split == "test") == test) photos_.push_back(all[k]);
  }
  if (photos_.empty())
    throw std::runtime_error(o.photos_dir + ": no photos (jpg/png) for the '" + o.split + "' split (" +
                             std::to_string(all.size()) + " in the folder)");
  cache_.resize(photos_.size());
}

cv::Mat HomographyDataset::Photo(int64_t item) const {
  std::lock_guard<std::mutex> lock(mutex_);
  cv::Mat& m = cache_[size_t(item)];
  if (m.empty()) {
    cv::Mat rgb = io::ReadImageRgb(photos_[size_t(item)]);
    if (rgb.depth() != CV_8U) rgb.convertTo(rgb, CV_8U, 1.0 / 257);
    const double s = double(options_.cache_side) / std::max(rgb.cols, rgb.rows);
    if (s < 1) cv::resize(rgb, rgb, cv::Size(), s, s, cv::INTER_AREA);
    if (std::min(rgb.cols, rgb.rows) < 16)
      throw std::runtime_error(photos_[size_t(item)] + ": too small for homography pairs");
    m = rgb;
  }
  return m;
}

std::vector<int64_t> HomographyDataset::SampleItems(int64_t n, uint64_t seed) const {
  std::mt19937_64 rng(seed);
  std::vector<int64_t> out;
  out.reserve(size_t(std::max<int64_t>(n, 0)));
  std::vector<int64_t> perm(photos_.size());
  while (int64_t(out.size()) < n) {
    std::iota(perm.begin(), perm.end(), 0);
    std::shuffle(perm.begin(), perm.end(), rng);
    for (int64_t p : perm) {
      if (int64_t(out.size()) == n) break;
      out.push_back(p);
    }
  }
  return out;
}

PairBatch HomographyDataset::Get(int64_t item, uint64_t seed) const {
  if (item < 0 || item >= size())
    throw std::out_of_range("homography dataset: item " + std::to_string(item) + " of " + std::to_string(size()));
  const HomographyDatasetOptions& o = options_;
  const cv::Mat photo = Photo(item);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u01(0, 1);
  const int W = o.width, H = o.height;
  // View A: a crop of the photo with the training aspect ratio; view B: A under a random
  // homography; each view then turned by its own in-plane rotation (view_rotation_deg) and
  // the v2 quarter turns / flip. Redrawn (crop, warp and rotations) until both views show
  // only photo pixels; later attempts shrink the crop and the warp.
  const double aspect = double(W) / H;
  const auto corners_inside = [&](const cv::Matx33d& view_to_photo) {
    for (const auto& [x, y] : {std::pair<double, double>{0, 0}, {W, 0}, {W, H}, {0, H}}) {
      const cv::Point2d p = Apply(view_to_photo, x, y);
      if (!(p.x >= 0 && p.y >= 0 && p.x <= photo.cols && p.y <= photo.rows)) return false;
    }
    return true;
  };
  const PairAugmentation aug = SampleAugmentation(o.augment, rng);
  const cv::Matx33d M_A0 = AugmentationPixelMap(aug.quarter_turns_A, aug.flip, W, H);
  const cv::Matx33d M_B0 = AugmentationPixelMap(aug.quarter_turns_B, aug.flip, W, H);
  cv::Matx33d photo_to_A, A_to_B = cv::Matx33d::eye(), M_A = M_A0, M_B = M_B0;
  bool inside = false;
  for (int attempt = 0; attempt < 60 && !inside; ++attempt) {
    const double amplitude = attempt < 20 ? 1.0 : std::pow(0.85, attempt - 19);
    const double shrink = attempt < 30 ? 1.0 : std::pow(0.9, attempt - 29);
    const double frac = (o.crop_min + (o.crop_max - o.crop_min) * u01(rng)) * shrink;
    const double cw = frac * std::min<double>(photo.cols, photo.rows * aspect), ch = cw / aspect;
    const double x0 = (photo.cols - cw) * u01(rng), y0 = (photo.rows - ch) * u01(rng);
    photo_to_A = cv::Matx33d(W / cw, 0, 0, 0, H / ch, 0, 0, 0, 1) * Translate(-x0, -y0);
    A_to_B = SampleWarp(o, amplitude, W, H, rng);
    const double ra = o.view_rotation_deg * (2 * u01(rng) - 1), rb = o.view_rotation_deg * (2 * u01(rng) - 1);
    M_A = RotationAbout(ra, W, H) * M_A0;
    M_B = RotationAbout(rb, W, H) * M_B0;
    inside = corners_inside((M_A * photo_to_A).inv()) && corners_inside((M_B * A_to_B * photo_to_A).inv());
  }
  if (!inside) {  // the whole photo, upright (always inside)
    photo_to_A = cv::Matx33d(double(W) / photo.cols, 0, 0, 0, double(H) / photo.rows, 0, 0, 0, 1);
    A_to_B = cv::Matx33d::eye();
    M_A = M_A0;
    M_B = M_B0;
  }
  const cv::Matx33d to_A = M_A * photo_to_A, to_B = M_B * A_to_B * photo_to_A;
  const cv::Matx33d H_px = M_B * A_to_B * M_A.inv();  // view A -> view B, pixels
  cv::Mat views[2];
  const cv::Matx33d maps[2] = {to_A, to_B};
  for (int v = 0; v < 2; ++v) {
    cv::Mat warped;
    cv::warpPerspective(photo, warped, cv::Mat(ToOpenCvPixels(maps[v])), cv::Size(W, H), cv::INTER_LINEAR,
                        cv::BORDER_REFLECT);
    views[v] = Photometric(warped, o, rng);
  }
  PairBatch b;
  b.im_A = io::ToNormalizedTensor(views[0]);
  b.im_B = io::ToNormalizedTensor(views[1]);
  const cv::Matx33d N(2.0 / W, 0, -1, 0, 2.0 / H, -1, 0, 0, 1);  // pixels -> normalised
  const cv::Matx33d H_n = N * H_px * N.inv();
  b.H_A_to_B = at::tensor(at::ArrayRef<double>(H_n.val, 9), at::kDouble).view({1, 3, 3}).to(at::kFloat);
  if (o.prior_detections) {
    const std::vector<cv::Point2d> sa = Sift(views[0], o.max_detections), sb = Sift(views[1], o.max_detections);
    b.detections_A = Repeatable(sa, sb, H_px, o.repeat_px, o.max_detections).unsqueeze(0);
    b.detections_B = Repeatable(sb, sa, H_px.inv(), o.repeat_px, o.max_detections).unsqueeze(0);
  } else {
    b.detections_A = at::full({1, o.max_detections, 2}, -1.0f);
    b.detections_B = at::full({1, o.max_detections, 2}, -1.0f);
  }
  const std::string name = std::filesystem::path(photos_[size_t(item)]).stem().string();
  b.names_A = {name + "#A"};
  b.names_B = {name + "#B"};
  return b;
}

}  // namespace dedode::train
