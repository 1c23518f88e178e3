#include "dedode/interop/features_h5.h"
#include "dedode/geometry/pixel_convention.h"

#include <ATen/ATen.h>

#include <stdexcept>

namespace dedode::interop {
namespace {

constexpr int64_t kMaxKeypoints = int64_t(1) << 24;   // per image
constexpr int64_t kMaxDim = 4096;                     // descriptor dimension
constexpr const char* kSteererAttribute = "steerer";  // on descriptors: the descriptor's steerer spec

}  // namespace

void FeaturesH5Options::Check() const {
  if (steerer && (steerer->size() > 1024 || steerer->find('\0') != std::string::npos || *steerer == "none"))
    throw std::invalid_argument(
        "FeaturesH5Options::steerer must be a steerer spec (\"\" for none) of at most 1024 "
        "bytes, got '" +
        steerer->substr(0, 64) + "'");
}

void WriteFeatures(io::H5File& file, const std::string& name, const feature::ImageFeatures& f, int inference_width,
                   int inference_height, const FeaturesH5Options& options, double detection_noise_px) {
  options.Check();
  io::CheckH5Name(name, file.path() + ": image name");
  if (!f.keypoints.defined() || f.keypoints.dim() != 2 || f.keypoints.size(1) != 2)
    throw std::invalid_argument(file.path() + ": '" + name + "': keypoints must be (N, 2)");
  const int64_t n = f.keypoints.size(0);
  if (!f.scores.defined() || f.scores.dim() != 1 || f.scores.size(0) != n)
    throw std::invalid_argument(file.path() + ": '" + name + "': scores must be (N,) with N = " + std::to_string(n));
  if (f.descriptions.defined() && (f.descriptions.dim() != 2 || f.descriptions.size(0) != n))
    throw std::invalid_argument(file.path() + ": '" + name +
                                "': descriptions must be (N, D) with N = " + std::to_string(n));
  if (f.keypoint_scales.defined() && (f.keypoint_scales.dim() != 1 || f.keypoint_scales.size(0) != n))
    throw std::invalid_argument(file.path() + ": '" + name +
                                "': keypoint_scales must be (N,) with N = " + std::to_string(n));
  if (f.keypoint_scales.defined() && !at::all(at::isfinite(f.keypoint_scales) & (f.keypoint_scales > 0)).item<bool>())
    throw std::invalid_argument(file.path() + ": '" + name + "': keypoint_scales must be positive and finite");
  if (f.width <= 0 || f.height <= 0 || inference_width <= 0 || inference_height <= 0)
    throw std::invalid_argument(file.path() + ": '" + name + "': image and inference sizes must be positive");
  if (file.Exists(name)) throw std::invalid_argument(file.path() + ": image '" + name + "' is already in the file");
  const at::ScalarType real = options.as_half ? at::kHalf : at::kFloat;
  file.WriteDataset(name + "/keypoints", geometry::KeypointsToOpenCv(f.keypoints.cpu()).contiguous());
  if (f.descriptions.defined()) {
    file.WriteDataset(name + "/descriptors", f.descriptions.cpu().to(at::kFloat).t().to(real).contiguous());
    if (options.steerer)
      file.WriteStringAttribute(name + "/descriptors", kSteererAttribute,
                                options.steerer->empty() ? "none" : *options.steerer);
  }
  file.WriteDataset(name + "/scores", f.scores.cpu().to(real).contiguous());
  if (f.keypoint_scales.defined())  // float32 also under as_half: the matchers compare levels exactly
    file.WriteDataset(name + "/keypoint_scales", f.keypoint_scales.cpu().to(at::kFloat).contiguous());
  file.WriteDataset(name + "/image_size", at::tensor({int64_t(f.width), int64_t(f.height)}, at::kLong));
  const double scale = 0.5 * (double(f.width) / inference_width + double(f.height) / inference_height);
  file.WriteAttribute(name + "/keypoints", "uncertainty", detection_noise_px * scale);
}

std::optional<std::string> ReadRecordedSteerer(const io::H5File& file, const std::string& name) {
  if (!file.Exists(name + "/descriptors")) return std::nullopt;
  std::optional<std::string> s = file.ReadStringAttribute(name + "/descriptors", kSteererAttribute);
  if (s && *s == "none") s = "";
  return s;
}

feature::ImageFeatures ReadFeatures(const io::H5File& file, const std::string& name) {
  const std::string where = file.path() + ": image '" + name + "'";
  if (!file.Exists(name + "/keypoints")) throw std::runtime_error(where + " is not in the features file");
  feature::ImageFeatures f;
  f.keypoints = file.ReadDataset(name + "/keypoints", at::kFloat, 2, 2 * kMaxKeypoints);
  if (f.keypoints.size(1) != 2)
    throw std::runtime_error(where + ": keypoints have " + std::to_string(f.keypoints.size(1)) +
                             " columns, expected 2");
  f.keypoints = geometry::KeypointsFromOpenCv(f.keypoints);
  const int64_t n = f.keypoints.size(0);
  if (file.Exists(name + "/scores")) {
    f.scores = file.ReadDataset(name + "/scores", at::kFloat, 1, kMaxKeypoints);
    if (f.scores.size(0) != n)
      throw std::runtime_error(where + ": " + std::to_string(f.scores.size(0)) + " scores for " + std::to_string(n) +
                               " keypoints");
  } else {
    f.scores = at::ones({n}, at::kFloat);
  }
  if (file.Exists(name + "/keypoint_scales")) {
    f.keypoint_scales = file.ReadDataset(name + "/keypoint_scales", at::kFloat, 1, kMaxKeypoints);
    if (f.keypoint_scales.size(0) != n)
      throw std::runtime_error(where + ": " + std::to_string(f.keypoint_scales.size(0)) + " keypoint_scales for " +
                               std::to_string(n) + " keypoints");
    if (!at::all(at::isfinite(f.keypoint_scales) & (f.keypoint_scales > 0)).item<bool>())
      throw std::runtime_error(where + ": keypoint_scales must be positive and finite");
  }
  if (file.Exists(name + "/descriptors")) {
    const at::Tensor d = file.ReadDataset(name + "/descriptors", at::kFloat, 2, kMaxDim * kMaxKeypoints);
    if (d.size(1) != n || d.size(0) > kMaxDim)
      throw std::runtime_error(where + ": descriptors are " + std::to_string(d.size(0)) + " x " +
                               std::to_string(d.size(1)) + ", expected D x " + std::to_string(n) +
                               " with D <= " + std::to_string(kMaxDim));
    f.descriptions = d.t().contiguous();
  }
  const at::Tensor size = file.ReadDataset(name + "/image_size", at::kLong, 1, 2);
  if (size.size(0) != 2) throw std::runtime_error(where + ": image_size must hold (width, height)");
  const int64_t w = size[0].item<int64_t>(), h = size[1].item<int64_t>();
  if (w <= 0 || h <= 0 || w > (1 << 20) || h > (1 << 20))
    throw std::runtime_error(where + ": image_size " + std::to_string(w) + " x " + std::to_string(h) +
                             " is out of range");
  f.width = static_cast<int>(w);
  f.height = static_cast<int>(h);
  return f;
}

std::vector<std::string> ListFeatureNames(const io::H5File& file) {
  std::vector<std::string> names;
  for (const std::string& g : file.LeafGroups())
    if (file.Exists(g + "/keypoints")) names.push_back(g);
  return names;
}

}  // namespace dedode::interop
