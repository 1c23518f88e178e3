#include "dedode/train/megadepth_dataset.h"

#include <ATen/ATen.h>

#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <random>
#include <set>
#include <stdexcept>

#include "dedode/io/depth_h5.h"
#include "dedode/io/image.h"
#include "dedode/io/numpy_pickle.h"
#include "dedode/io/prior_detections.h"

namespace dedode::train {
namespace fs = std::filesystem;
namespace {

using Kind = io::PickleValue::Kind;

// Scenes the official builder skips (MegadepthBuilder.loftr_ignore_scenes / imc21_scenes).
const std::set<std::string> kLoftrIgnore = {"0121", "0133", "0168", "0178", "0229", "0349", "0412",
                                            "0430", "0443", "1001", "5014", "5015", "5016"};
const std::set<std::string> kImc21 = {"0008", "0019", "0021", "0024", "0025", "0032", "0063", "1589"};

std::string OptionalString(const io::PickleValue& v, const std::string& what) {
  if (v.kind == Kind::kNone) return "";
  if (v.kind != Kind::kString) throw std::runtime_error(what + ": expected a path or None, got " + v.Describe());
  return v.s;
}

// Shifts (C, H, W) content by (tx, ty) pixels; uncovered pixels become 0 (tvf.affine).
at::Tensor Shift(const at::Tensor& x, int tx, int ty) {
  const int64_t H = x.size(-2), W = x.size(-1);
  at::Tensor out = at::zeros_like(x);
  const int64_t w = W - std::abs(tx), h = H - std::abs(ty);
  if (w <= 0 || h <= 0) return out;
  out.narrow(-1, std::max(tx, 0), w)
      .narrow(-2, std::max(ty, 0), h)
      .copy_(x.narrow(-1, std::max(-tx, 0), w).narrow(-2, std::max(-ty, 0), h));
  return out;
}

}  // namespace

void MegaDepthDatasetOptions::Check() const {
  if (data_root.empty()) throw std::invalid_argument("MegaDepth dataset: data_root is empty");
  if (split != "train" && split != "test" && split != "custom")
    throw std::invalid_argument("MegaDepth dataset: split must be train, test or custom, got '" + split + "'");
  if (split == "custom" && scenes.empty()) throw std::invalid_argument("MegaDepth dataset: split custom needs scenes");
  if (width < 8 || height < 8 || width % 8 || height % 8)
    throw std::invalid_argument("MegaDepth dataset: width and height must be multiples of 8 (>= 8), got " +
                                std::to_string(width) + "x" + std::to_string(height));
  if (augment.rotate && width != height)
    throw std::invalid_argument("MegaDepth dataset: quarter-turn rotations need square images (width == height)");
  if (shake < 0 || shake >= std::min(width, height) / 2)
    throw std::invalid_argument("MegaDepth dataset: shake must be in [0, min(width, height) / 2)");
  if (min_overlaps.empty()) throw std::invalid_argument("MegaDepth dataset: min_overlaps is empty");
  for (double m : min_overlaps)
    if (!(m >= 0 && m < max_overlap))
      throw std::invalid_argument("MegaDepth dataset: need 0 <= min_overlap < max_overlap");
  if (max_detections < 1 || max_pairs_per_scene < 1 || !(scene_weight_alpha >= 0))
    throw std::invalid_argument("MegaDepth dataset: max_detections and max_pairs_per_scene must be >= 1, alpha >= 0");
}

MegaDepthDataset::MegaDepthDataset(const MegaDepthDatasetOptions& o) : options_(o) {
  o.Check();
  const fs::path info_dir = fs::path(o.data_root) / "prep_scene_info";
  if (!fs::is_directory(info_dir))
    throw std::runtime_error(info_dir.string() + ": no such folder (need prep_scene_info/<scene>.npy)");
  std::vector<std::string> names;
  if (o.split == "custom") {
    names = o.scenes;
  } else if (o.split == "test") {
    names = o.test_scenes;
  } else {
    for (const auto& e : fs::directory_iterator(info_dir))
      if (e.is_regular_file() && e.path().extension() == ".npy") names.push_back(e.path().stem().string());
    std::sort(names.begin(), names.end());
    names.erase(std::remove_if(names.begin(), names.end(),
                               [&](const std::string& n) {
                                 return std::find(o.test_scenes.begin(), o.test_scenes.end(), n) != o.test_scenes.end();
                               }),
                names.end());
  }
  names.erase(std::remove_if(names.begin(), names.end(),
                             [&](const std::string& n) {
                               return (o.ignore_loftr_scenes && kLoftrIgnore.count(n)) ||
                                      (o.ignore_imc21_scenes && kImc21.count(n));
                             }),
              names.end());
  if (names.empty()) throw std::runtime_error(info_dir.string() + ": no scenes for split '" + o.split + "'");
  const std::string det_dir = o.detections_dir.empty() ? (info_dir / "detections").string() : o.detections_dir;
  std::mt19937_64 rng(o.seed);
  for (const std::string& name : names) {
    const std::string path = (info_dir / (name + ".npy")).string();
    io::PickleValuePtr root = io::LoadNumpyPickle(path);
    if (root->kind != Kind::kDict) throw std::runtime_error(path + ": scene info is not a dict");
    const auto& ims = io::ObjectElements(io::RequireField(*root, "image_paths", path), path + ": image_paths");
    const auto& deps = io::ObjectElements(io::RequireField(*root, "depth_paths", path), path + ": depth_paths");
    const auto& Ks = io::ObjectElements(io::RequireField(*root, "intrinsics", path), path + ": intrinsics");
    const auto& Ts = io::ObjectElements(io::RequireField(*root, "poses", path), path + ": poses");
    const size_t n = ims.size();
    if (deps.size() != n || Ks.size() != n || Ts.size() != n)
      throw std::runtime_error(path + ": image_paths, depth_paths, intrinsics and poses differ in length");
    const std::vector<double> pairs = io::ToDoubles(io::RequireField(*root, "pairs", path), path + ": pairs");
    const std::vector<double> overlaps = io::ToDoubles(io::RequireField(*root, "overlaps", path), path + ": overlaps");
    if (pairs.size() != 2 * overlaps.size())
      throw std::runtime_error(path + ": pairs (" + std::to_string(pairs.size() / 2) + ") and overlaps (" +
                               std::to_string(overlaps.size()) + ") differ in length");
    Scene sc;
    sc.name = name;
    sc.K.assign(9 * n, 0.0);
    sc.T.assign(16 * n, 0.0);
    std::vector<bool> usable(n, false);
    for (size_t k = 0; k < n; ++k) {
      const std::string what = path + ": image " + std::to_string(k);
      sc.image_paths.push_back(OptionalString(*ims[k], what + " path"));
      sc.depth_paths.push_back(OptionalString(*deps[k], what + " depth path"));
      if (sc.image_paths.back().empty() || sc.depth_paths.back().empty() || Ks[k]->kind == Kind::kNone ||
          Ts[k]->kind == Kind::kNone)
        continue;
      const cv::Matx33d K = io::ToMatx33(*Ks[k], what + " intrinsics");
      const cv::Matx44d T = io::ToMatx44(*Ts[k], what + " pose");
      std::copy(K.val, K.val + 9, sc.K.begin() + long(9 * k));
      std::copy(T.val, T.val + 16, sc.T.begin() + long(16 * k));
      usable[k] = true;
    }
    if (o.prior_detections) {
      const std::string dpath = det_dir + "/detections_" + name + ".npy";
      if (!fs::exists(dpath))
        throw std::runtime_error(dpath +
                                 ": prior detections missing (make them with `dedode prep-detections`, "
                                 "or train with prior_detections = false)");
      const auto dets = io::LoadDetectionsNpy(dpath);
      sc.detections.resize(n);
      for (size_t k = 0; k < std::min(n, dets.size()); ++k) {
        const size_t m = std::min<size_t>(dets[k].size(), size_t(o.max_detections));
        sc.detections[k].reserve(2 * m);
        for (size_t r = 0; r < m; ++r) {
          sc.detections[k].push_back(dets[k][r][0]);
          sc.detections[k].push_back(dets[k][r][1]);
        }
      }
    }
    const int si = int(scenes_.size());
    for (double min_ov : o.min_overlaps) {
      std::vector<Item> copy;
      for (size_t p = 0; p < overlaps.size(); ++p) {
        const double ov = overlaps[p];
        const int64_t i = int64_t(pairs[2 * p]), j = int64_t(pairs[2 * p + 1]);
        if (i < 0 || j < 0 || size_t(i) >= n || size_t(j) >= n)
          throw std::runtime_error(path + ": pair " + std::to_string(p) + " has an image index out of range");
        if (ov > min_ov && ov < o.max_overlap && usable[size_t(i)] && usable[size_t(j)]) copy.push_back({si, i, j});
      }
      if (int64_t(copy.size()) > o.max_pairs_per_scene) {
        std::shuffle(copy.begin(), copy.end(), rng);
        copy.resize(size_t(o.max_pairs_per_scene));
      }
      const double w = copy.empty() ? 0.0 : std::pow(double(copy.size()), -o.scene_weight_alpha);
      for (const Item& it : copy) {
        items_.push_back(it);
        weights_.push_back(w);
      }
    }
    scenes_.push_back(std::move(sc));
    scene_names_.push_back(name);
  }
  if (items_.empty())
    throw std::runtime_error(info_dir.string() + ": no pair passes the overlap ranges in the selected scenes");
}

std::vector<int64_t> MegaDepthDataset::SampleItems(int64_t n, uint64_t seed) const {
  // Efraimidis-Spirakis: keep the n largest u^(1/w); equals sequential weighted draws
  // without replacement.
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  std::vector<std::pair<double, int64_t>> keys(items_.size());
  for (size_t k = 0; k < items_.size(); ++k) {
    const double u = std::max(U(rng), 1e-300);
    keys[k] = {weights_[k] > 0 ? std::log(u) / weights_[k] : -INFINITY, int64_t(k)};
  }
  n = std::min<int64_t>(n, int64_t(keys.size()));
  std::partial_sort(keys.begin(), keys.begin() + n, keys.end(), [](const auto& a, const auto& b) {
    return a.first > b.first || (a.first == b.first && a.second < b.second);
  });
  std::vector<int64_t> out(static_cast<size_t>(n));
  for (int64_t k = 0; k < n; ++k) out[size_t(k)] = keys[size_t(k)].second;
  return out;
}

PairBatch MegaDepthDataset::Get(int64_t item, uint64_t seed) const {
  if (item < 0 || item >= size())
    throw std::out_of_range("MegaDepth dataset: item " + std::to_string(item) + " of " + std::to_string(size()));
  const MegaDepthDatasetOptions& o = options_;
  const Item& it = items_[size_t(item)];
  const Scene& sc = scenes_[size_t(it.scene)];
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<int> shake(-o.shake, o.shake);
  ViewSample views[2];
  std::string names[2];
  for (int v = 0; v < 2; ++v) {
    const int64_t k = v == 0 ? it.i : it.j;
    const std::string im_path = (fs::path(o.data_root) / sc.image_paths[size_t(k)]).string();
    const cv::Mat rgb = io::ReadImageRgb(im_path);
    const int wi = rgb.cols, hi = rgb.rows;
    ViewSample& s = views[v];
    s.image = io::ToNormalizedTensor(io::ResizeBicubicPil(rgb, o.width, o.height))[0];
    const std::string d_path = (fs::path(o.data_root) / sc.depth_paths[size_t(k)]).string();
    cv::Mat depth = io::ReadDepthH5(d_path);
    if (depth.type() != CV_32F) depth.convertTo(depth, CV_32F);
    const at::Tensor d = at::from_blob(depth.ptr<float>(), {1, 1, depth.rows, depth.cols}, at::kFloat).clone();
    s.depth = at::upsample_bilinear2d(d, {o.height, o.width}, false)[0][0].contiguous();
    const double sx = double(o.width) / wi, sy = double(o.height) / hi;
    cv::Matx33d K(sc.K.data() + 9 * k);
    K = cv::Matx33d(sx, 0, 0, 0, sy, 0, 0, 0, 1) * K;
    const int tx = o.shake ? shake(rng) : 0, ty = o.shake ? shake(rng) : 0;
    K(0, 2) += tx;
    K(1, 2) += ty;
    s.image = Shift(s.image, tx, ty);
    s.depth = Shift(s.depth, tx, ty);
    s.K = at::tensor(at::ArrayRef<double>(K.val, 9), at::kDouble).view({3, 3}).to(at::kFloat);
    s.detections = at::full({o.max_detections, 2}, -1.0f);
    if (!sc.detections.empty()) {
      const std::vector<float>& det = sc.detections[size_t(k)];
      const int64_t m = int64_t(det.size() / 2);
      auto acc = s.detections.accessor<float, 2>();
      for (int64_t r = 0; r < m; ++r) {
        acc[r][0] = float(det[size_t(2 * r)] * sx + tx);
        acc[r][1] = float(det[size_t(2 * r + 1)] * sy + ty);
      }
    }
    names[v] = fs::path(sc.image_paths[size_t(k)]).stem().string();
  }
  AugmentPair(&views[0], &views[1], SampleAugmentation(o.augment, rng));
  const cv::Matx44d T1(sc.T.data() + 16 * it.i), T2(sc.T.data() + 16 * it.j);
  const cv::Matx44d T12 = T2 * T1.inv();
  PairBatch b;
  b.im_A = views[0].image.unsqueeze(0);
  b.im_B = views[1].image.unsqueeze(0);
  b.depth_A = views[0].depth.unsqueeze(0);
  b.depth_B = views[1].depth.unsqueeze(0);
  b.K1 = views[0].K.unsqueeze(0);
  b.K2 = views[1].K.unsqueeze(0);
  b.T_1to2 = at::tensor(at::ArrayRef<double>(T12.val, 16), at::kDouble).view({1, 4, 4}).to(at::kFloat);
  b.detections_A = views[0].detections.unsqueeze(0);
  b.detections_B = views[1].detections.unsqueeze(0);
  b.names_A = {names[0]};
  b.names_B = {names[1]};
  return b;
}

}  // namespace dedode::train
