#include "dedode/eval/feature_cache.h"

#include <ATen/ATen.h>

#include <cstdio>
#include <filesystem>
#include <iomanip>
#include <sstream>

#include "dedode/io/npy.h"
#include "dedode/io/zip_archive.h"
#include "dedode/models/fused_net.h"
#include "dedode/util/fnv1a.h"

namespace dedode::eval {

std::string HashHex(const std::string& text) {
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(util::Fnv1a64(text)));
  return buf;
}

std::string FileIdentity(const std::string& path) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const auto size = fs::file_size(path, ec);
  const auto mtime = fs::last_write_time(path, ec).time_since_epoch().count();
  return fs::absolute(path).string() + ":" + std::to_string(ec ? 0 : size) + ":" + std::to_string(ec ? 0 : mtime);
}

FeatureCache::FeatureCache(std::string dir, std::string model_key, const feature::ExtractorOptions& o)
    : dir_(std::move(dir)) {
  std::ostringstream k;
  k << model_key << "|" << o.size.width << "x" << o.size.height << (o.size.keep_aspect ? "a" : "") << "|"
    << o.keypoints.num_keypoints << "|" << o.keypoints.increase_coverage << o.keypoints.use_nms << o.keypoints.nms_size
    << o.keypoints.remove_borders << o.keypoints.border << "|" << models::PrecisionName(o.precision)
    << (o.reference_engine ? "|ref" : "")
    // The encoder algorithm as it resolves here (auto means Winograd under bf16 on AVX-512
    // CPUs): features of the two engines differ slightly and must not be mixed.
    << "|enc=" << models::EncoderConvName(models::ResolveEncoderConv(o.precision, o.encoder_conv, o.device));
  if (!feature::IsSingleScale(o.scales)) {  // single-scale keys stay as they were
    k << "|scales=" << std::setprecision(9);
    for (double s : o.scales) k << s << ",";
  }
  key_ = k.str();
  if (!dir_.empty()) std::filesystem::create_directories(dir_);
}

std::string FeatureCache::PathFor(const std::string& image_path) const {
  return dir_ + "/" + HashHex(key_ + "|" + FileIdentity(image_path)) + ".npz";
}

std::optional<feature::ImageFeatures> FeatureCache::Load(const std::string& image_path) const {
  if (dir_.empty()) return std::nullopt;
  const std::string p = PathFor(image_path);
  if (!std::filesystem::exists(p)) return std::nullopt;
  try {
    io::ZipArchive z(p);
    feature::ImageFeatures f;
    f.keypoints = io::ParseNpy(z.Read("keypoints.npy"), p);
    f.scores = io::ParseNpy(z.Read("scores.npy"), p);
    if (z.Find("descriptions.npy")) f.descriptions = io::ParseNpy(z.Read("descriptions.npy"), p);
    if (z.Find("keypoint_scales.npy")) f.keypoint_scales = io::ParseNpy(z.Read("keypoint_scales.npy"), p);
    const at::Tensor size = io::ParseNpy(z.Read("size.npy"), p);
    f.width = int(size[0].item<int64_t>());
    f.height = int(size[1].item<int64_t>());
    return f;
  } catch (const std::exception&) {
    return std::nullopt;  // unreadable entry (interrupted write): recompute and overwrite
  }
}

void FeatureCache::Store(const std::string& image_path, const feature::ImageFeatures& f) const {
  if (dir_.empty()) return;
  const std::string p = PathFor(image_path);
  const std::string tmp = p + ".tmp";
  {
    io::ZipWriter w(tmp);
    w.Add("keypoints.npy", io::EncodeNpy(f.keypoints));
    w.Add("scores.npy", io::EncodeNpy(f.scores));
    if (f.descriptions.defined()) w.Add("descriptions.npy", io::EncodeNpy(f.descriptions));
    if (f.keypoint_scales.defined()) w.Add("keypoint_scales.npy", io::EncodeNpy(f.keypoint_scales));
    w.Add("size.npy", io::EncodeNpy(at::tensor({int64_t(f.width), int64_t(f.height)})));
    w.Finish();
  }
  std::filesystem::rename(tmp, p);  // atomic: a crash never leaves a half-written entry
}

}  // namespace dedode::eval
