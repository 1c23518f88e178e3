#include "dedode/feature/opencv_adapters.h"

#include <ATen/ATen.h>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "dedode/io/color.h"
#include "dedode/io/image.h"
#include "dedode/geometry/pixel_convention.h"

namespace dedode::feature {
namespace {

constexpr float kKeypointSize = 8;  // nominal: one stride-8 cell

// OpenCV image (BGR / BGRA / grey, 8 or 16 bit) -> the RGB cv::Mat io::PrepareImage takes.
cv::Mat ToRgb(cv::InputArray image) {
  const cv::Mat m = image.getMat();
  if (m.empty()) CV_Error(cv::Error::StsBadArg, "DeDoDeFeature2D: empty image");
  try {
    return io::DecodedToRgb(m, "DeDoDeFeature2D");
  } catch (const std::runtime_error& e) {
    CV_Error(cv::Error::StsBadArg, e.what());
  }
}

cv::Mat RowsToMat(const at::Tensor& t) {  // (K, D) float32 CPU -> CV_32F K x D (copied)
  const at::Tensor c = t.to(at::kCPU, at::kFloat).contiguous();
  return cv::Mat(int(c.size(0)), int(c.size(1)), CV_32F, c.data_ptr<float>()).clone();
}

// OpenCV keypoints -> (K, 2) float32 pixels in dedode's convention.
at::Tensor DedodePixels(const std::vector<cv::KeyPoint>& k) {
  at::Tensor t = at::empty({int64_t(k.size()), 2});
  auto a = t.accessor<float, 2>();
  for (size_t i = 0; i < k.size(); ++i) {
    const cv::Point2f q = geometry::FromOpenCv(k[i].pt);
    a[int64_t(i)][0] = q.x;
    a[int64_t(i)][1] = q.y;
  }
  return t;
}

at::Tensor MatToRows(const cv::Mat& m, const char* what) {
  if (m.empty()) return at::empty({0, 0});
  if (m.type() != CV_32F || m.dims != 2)
    CV_Error(cv::Error::StsBadArg, std::string("DescriptorMatcher: ") + what + " must be CV_32F rows");
  const cv::Mat c = m.isContinuous() ? m : m.clone();
  return at::from_blob(const_cast<float*>(c.ptr<float>()), {c.rows, c.cols}, at::kFloat).clone();
}

}  // namespace

cv::Ptr<DeDoDeFeature2D> DeDoDeFeature2D::create(std::shared_ptr<Extractor> extractor) {
  return cv::makePtr<DeDoDeFeature2D>(std::move(extractor));
}

DeDoDeFeature2D::DeDoDeFeature2D(std::shared_ptr<Extractor> extractor) : extractor_(std::move(extractor)) {
  if (!extractor_) CV_Error(cv::Error::StsNullPtr, "DeDoDeFeature2D: no extractor");
}

int DeDoDeFeature2D::descriptorSize() const { return extractor_->descriptor_dim(); }

void DeDoDeFeature2D::detectAndCompute(cv::InputArray image, cv::InputArray mask, std::vector<cv::KeyPoint>& keypoints,
                                       cv::OutputArray descriptors, bool useProvidedKeypoints) {
  const cv::Mat rgb = ToRgb(image);
  const cv::Mat m = mask.getMat();
  if (!m.empty() && (m.type() != CV_8U || m.size() != rgb.size()))
    CV_Error(cv::Error::StsBadArg, "DeDoDeFeature2D: the mask must be CV_8U of the image's size");
  const bool want_desc = descriptors.needed();
  const io::PreparedImage prepared = io::PrepareImage(rgb, extractor_->options().size);
  at::Tensor desc;
  if (useProvidedKeypoints) {
    if (want_desc) desc = extractor_->Describe(prepared, DedodePixels(keypoints));
  } else {
    if (want_desc && !extractor_->has_descriptor())
      CV_Error(cv::Error::StsBadArg, "DeDoDeFeature2D: compute needs an extractor with a descriptor");
    const ImageFeatures f = extractor_->Extract(prepared);
    auto k = f.keypoints.accessor<float, 2>();
    auto s = f.scores.accessor<float, 1>();
    std::vector<float> level_scale;
    if (f.keypoint_scales.defined()) {
      const at::Tensor ks = f.keypoint_scales.contiguous();
      level_scale.assign(ks.data_ptr<float>(), ks.data_ptr<float>() + ks.numel());
    }
    std::vector<int64_t> keep;
    keypoints.clear();
    for (int64_t i = 0; i < k.size(0); ++i) {
      const cv::Point2f q = geometry::ToOpenCv(cv::Point2f(k[i][0], k[i][1]));
      const float x = q.x, y = q.y;
      if (!m.empty()) {
        const int c = std::clamp(int(std::lround(x)), 0, m.cols - 1),
                  r = std::clamp(int(std::lround(y)), 0, m.rows - 1);
        if (!m.at<uint8_t>(r, c)) continue;
      }
      // Multi-scale features: a keypoint of the level at scale s covers 1 / s times the area.
      const float size = level_scale.empty() ? kKeypointSize : kKeypointSize / level_scale[size_t(i)];
      keypoints.emplace_back(cv::Point2f(x, y), size, -1.f, s[i], 0, -1);
      keep.push_back(i);
    }
    if (want_desc) desc = f.descriptions.index_select(0, at::tensor(keep, at::kLong));
  }
  if (want_desc) RowsToMat(desc).copyTo(descriptors);
}

cv::Ptr<DualSoftmaxDescriptorMatcher> DualSoftmaxDescriptorMatcher::create(const MatcherOptions& options) {
  return cv::makePtr<DualSoftmaxDescriptorMatcher>(options);
}

DualSoftmaxDescriptorMatcher::DualSoftmaxDescriptorMatcher(const MatcherOptions& options) : options_(options) {
  options_.Check();
}

cv::Ptr<cv::DescriptorMatcher> DualSoftmaxDescriptorMatcher::clone(bool emptyTrainData) const {
  auto c = cv::makePtr<DualSoftmaxDescriptorMatcher>(options_);
  if (!emptyTrainData) c->add(getTrainDescriptors());
  return c;
}

Matches DualSoftmaxDescriptorMatcher::MatchRows(const at::Tensor& q, const at::Tensor& t) const {
  return DualSoftmaxMatch(q, t, options_);
}

cv::Ptr<LightGlueDescriptorMatcher> LightGlueDescriptorMatcher::create(std::shared_ptr<const LightGlueMatcher> m) {
  return cv::makePtr<LightGlueDescriptorMatcher>(std::move(m));
}

LightGlueDescriptorMatcher::LightGlueDescriptorMatcher(std::shared_ptr<const LightGlueMatcher> m)
    : matcher_(std::move(m)) {
  if (!matcher_) CV_Error(cv::Error::StsNullPtr, "LightGlueDescriptorMatcher: no LightGlueMatcher");
}

void LightGlueDescriptorMatcher::setKeypoints(const std::vector<cv::KeyPoint>& query, cv::Size query_image,
                                              const std::vector<cv::KeyPoint>& train, cv::Size train_image) {
  if (query_image.width <= 0 || query_image.height <= 0 || train_image.width <= 0 || train_image.height <= 0)
    CV_Error(cv::Error::StsBadArg, "LightGlueDescriptorMatcher: image sizes must be positive");
  query_kpts_ = DedodePixels(query);
  train_kpts_ = DedodePixels(train);
  query_size_ = query_image;
  train_size_ = train_image;
}

cv::Ptr<cv::DescriptorMatcher> LightGlueDescriptorMatcher::clone(bool emptyTrainData) const {
  auto c = cv::makePtr<LightGlueDescriptorMatcher>(matcher_);
  c->query_kpts_ = query_kpts_;
  c->train_kpts_ = train_kpts_;
  c->query_size_ = query_size_;
  c->train_size_ = train_size_;
  if (!emptyTrainData) c->add(getTrainDescriptors());
  return c;
}

Matches LightGlueDescriptorMatcher::MatchRows(const at::Tensor& q, const at::Tensor& t) const {
  if (!query_kpts_.defined())
    CV_Error(cv::Error::StsError, "LightGlueDescriptorMatcher: call setKeypoints before match");
  if (query_kpts_.size(0) != q.size(0) || train_kpts_.size(0) != t.size(0))
    CV_Error(cv::Error::StsBadArg,
             "LightGlueDescriptorMatcher: setKeypoints gave " + std::to_string(query_kpts_.size(0)) + " query and " +
                 std::to_string(train_kpts_.size(0)) + " train keypoints for " + std::to_string(q.size(0)) + " and " +
                 std::to_string(t.size(0)) + " descriptor rows");
  LightGlueInput a, b;
  a.keypoints = query_kpts_;
  a.descriptions = q;
  a.width = query_size_.width;
  a.height = query_size_.height;
  b.keypoints = train_kpts_;
  b.descriptions = t;
  b.width = train_size_.width;
  b.height = train_size_.height;
  try {
    return matcher_->Match(a, b).matches;
  } catch (const std::invalid_argument& e) {
    CV_Error(cv::Error::StsBadArg, e.what());
  }
}

void MutualDescriptorMatcher::knnMatchImpl(cv::InputArray queryDescriptors,
                                           std::vector<std::vector<cv::DMatch>>& matches, int k,
                                           cv::InputArrayOfArrays masks, bool compactResult) {
  const std::string name = Name();
  if (k != 1) CV_Error(cv::Error::StsNotImplemented, name + ": only k = 1 (mutual matches)");
  // match(query, train, ...) passes one empty mask: only non-empty ones are refused.
  for (size_t i = 0; !masks.empty() && i < masks.total(); ++i)
    if (!masks.getMat(int(i)).empty()) CV_Error(cv::Error::StsNotImplemented, name + ": masks are not supported");
  const std::vector<cv::Mat>& train = getTrainDescriptors();
  if (train.size() != 1) CV_Error(cv::Error::StsBadArg, name + ": exactly one train descriptor set is supported");
  const at::Tensor q = MatToRows(queryDescriptors.getMat(), "query descriptors");
  const at::Tensor t = MatToRows(train[0], "train descriptors");
  matches.assign(size_t(q.size(0)), {});
  if (q.size(0) > 0 && t.size(0) > 0) {
    const Matches m = MatchRows(q, t);
    auto idx = m.indices.accessor<int64_t, 2>();
    auto p = m.probabilities.accessor<float, 1>();
    for (int64_t r = 0; r < idx.size(0); ++r)
      matches[size_t(idx[r][0])].emplace_back(int(idx[r][0]), int(idx[r][1]), 0, 1.f - p[r]);
  }
  if (compactResult)
    matches.erase(std::remove_if(matches.begin(), matches.end(), [](const auto& v) { return v.empty(); }),
                  matches.end());
}

void MutualDescriptorMatcher::radiusMatchImpl(cv::InputArray, std::vector<std::vector<cv::DMatch>>&, float,
                                              cv::InputArrayOfArrays, bool) {
  CV_Error(cv::Error::StsNotImplemented, std::string(Name()) + ": radiusMatch is not supported");
}

}  // namespace dedode::feature
