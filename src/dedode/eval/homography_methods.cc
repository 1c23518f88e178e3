#include "dedode/eval/homography_methods.h"

#include <ATen/ATen.h>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include <optional>
#include <stdexcept>

#include "dedode/eval/pixel_convention.h"
#include "dedode/feature/steered_feature_matcher.h"
#include "dedode/feature/steered_lightglue.h"
#include "dedode/io/image.h"

namespace dedode::eval {

void SiftOptions::Check() const {
  if (num_features < 0) throw std::invalid_argument("SiftOptions: num_features must be >= 0");
  if (!(ratio > 0 && ratio <= 1)) throw std::invalid_argument("SiftOptions: ratio must be in (0, 1]");
}
namespace {

class SiftMethod : public HomographyMethod {
 public:
  explicit SiftMethod(const SiftOptions& o) : o_(o), sift_(cv::SIFT::create(o.num_features)) {}
  std::string name() const override { return "SIFT (OpenCV) + ratio " + std::to_string(o_.ratio).substr(0, 4); }
  MatchedPoints Match(const cv::Mat& rgb0, const cv::Mat& rgb1) override {
    std::vector<cv::KeyPoint> k0, k1;
    cv::Mat d0, d1, g0, g1;
    cv::cvtColor(rgb0, g0, cv::COLOR_RGB2GRAY);
    cv::cvtColor(rgb1, g1, cv::COLOR_RGB2GRAY);
    sift_->detectAndCompute(g0, cv::noArray(), k0, d0);
    sift_->detectAndCompute(g1, cv::noArray(), k1, d1);
    MatchedPoints m;
    for (const auto& k : k0) m.kpts0.push_back(geometry::FromOpenCv(cv::Point2d(k.pt)));
    for (const auto& k : k1) m.kpts1.push_back(geometry::FromOpenCv(cv::Point2d(k.pt)));
    if (k0.size() < 2 || k1.size() < 2) return m;
    cv::BFMatcher bf(cv::NORM_L2);
    std::vector<std::vector<cv::DMatch>> knn01, knn10;
    bf.knnMatch(d0, d1, knn01, 2);
    std::vector<int> back(k1.size(), -1);
    if (o_.mutual) {
      std::vector<std::vector<cv::DMatch>> nn10;
      bf.knnMatch(d1, d0, nn10, 1);
      for (const auto& v : nn10)
        if (!v.empty()) back[v[0].queryIdx] = v[0].trainIdx;
    }
    for (const auto& v : knn01) {
      if (v.size() < 2 || v[0].distance >= o_.ratio * v[1].distance) continue;
      if (o_.mutual && back[v[0].trainIdx] != v[0].queryIdx) continue;
      m.match0.push_back(m.kpts0[v[0].queryIdx]);
      m.match1.push_back(m.kpts1[v[0].trainIdx]);
    }
    return m;
  }

 private:
  SiftOptions o_;
  cv::Ptr<cv::SIFT> sift_;
};

class DeDoDeMethod : public HomographyMethod {
 public:
  DeDoDeMethod(std::shared_ptr<feature::Extractor> ex, std::shared_ptr<const feature::FeatureMatcher> m,
               std::string label)
      : ex_(std::move(ex)), m_(std::move(m)), label_(std::move(label)) {}
  DeDoDeMethod(std::shared_ptr<feature::Extractor> ex, const feature::SteeredMatcherOptions& m,
               const feature::Steerer& s, std::string label, const feature::LevelSelectionOptions& levels)
      : ex_(std::move(ex)), steered_(m), steerer_(s), levels_(levels), label_(std::move(label)) {}
  DeDoDeMethod(std::shared_ptr<feature::Extractor> ex, std::shared_ptr<const feature::FeatureMatcher> lightglue,
               const feature::SteeredMatcherOptions& estimate, const feature::Steerer& s, std::string label)
      : ex_(std::move(ex)),
        m_(std::move(lightglue)),
        steered_(estimate),
        steerer_(s),
        levels_(m_->options().levels),
        label_(std::move(label)) {}
  std::string name() const override { return label_; }
  MatchedPoints Match(const cv::Mat& rgb0, const cv::Mat& rgb1) override {
    const auto& size = ex_->options().size;
    const feature::ImageFeatures f0 = ex_->Extract(io::PrepareImage(rgb0, size));
    const feature::ImageFeatures f1 = ex_->Extract(io::PrepareImage(rgb1, size));
    const auto match = [&](const feature::ImageFeatures& a, const feature::ImageFeatures& b) {
      return steerer_ && m_ ? feature::SteeredLightGlueMatch(*m_, a, b, *steerer_, steered_).match.matches
             : steerer_     ? feature::SteeredMatch(a.descriptions, b.descriptions, *steerer_, steered_).matches
                            : m_->Match(a, b).matches;
    };
    // Multi-scale features: FeatureMatcher picks the levels itself; the steered methods here
    // pick them with the steered estimate first (feature/pyramid_levels.h).
    const feature::Matches mt =
        steerer_ && feature::IsPyramidPair(f0, f1)
            ? feature::MatchPyramidLevels(
                  f0, f1, feature::SteeredLevelMatcher(*steerer_, steered_.matcher, ex_->device()), match, levels_)
                  .matches
            : match(f0, f1);
    MatchedPoints m;
    auto a = f0.keypoints.accessor<float, 2>(), b = f1.keypoints.accessor<float, 2>();
    for (int64_t i = 0; i < a.size(0); ++i) m.kpts0.emplace_back(a[i][0], a[i][1]);
    for (int64_t i = 0; i < b.size(0); ++i) m.kpts1.emplace_back(b[i][0], b[i][1]);
    const at::Tensor idx = mt.indices.to(at::kCPU);
    auto ii = idx.accessor<int64_t, 2>();
    for (int64_t k = 0; k < idx.size(0); ++k) {
      m.match0.push_back(m.kpts0[ii[k][0]]);
      m.match1.push_back(m.kpts1[ii[k][1]]);
    }
    return m;
  }

 private:
  std::shared_ptr<feature::Extractor> ex_;
  std::shared_ptr<const feature::FeatureMatcher> m_;  // unless steered dual-softmax
  feature::SteeredMatcherOptions steered_;
  std::optional<feature::Steerer> steerer_;
  feature::LevelSelectionOptions levels_;  // steered methods on pyramids: the level pair's estimate
  std::string label_;
};

}  // namespace

std::unique_ptr<HomographyMethod> MakeSiftMethod(const SiftOptions& o) {
  o.Check();
  return std::make_unique<SiftMethod>(o);
}

std::unique_ptr<HomographyMethod> MakeDeDoDeMethod(std::shared_ptr<feature::Extractor> ex,
                                                   std::shared_ptr<const feature::FeatureMatcher> m,
                                                   const std::string& label) {
  if (!ex) throw std::invalid_argument("MakeDeDoDeMethod: no extractor");
  if (!m) throw std::invalid_argument("MakeDeDoDeMethod: no matcher");
  return std::make_unique<DeDoDeMethod>(std::move(ex), std::move(m), label);
}

std::unique_ptr<HomographyMethod> MakeSteeredDeDoDeMethod(std::shared_ptr<feature::Extractor> extractor,
                                                          const feature::SteeredMatcherOptions& matcher,
                                                          const feature::Steerer& steerer, const std::string& label,
                                                          const feature::LevelSelectionOptions& levels) {
  if (!extractor || !extractor->has_descriptor())
    throw std::invalid_argument("MakeSteeredDeDoDeMethod: needs an extractor with a descriptor");
  matcher.Check();
  levels.Check();
  return std::make_unique<DeDoDeMethod>(std::move(extractor), matcher, steerer, label, levels);
}

std::unique_ptr<HomographyMethod> MakeSteeredLightGlueDeDoDeMethod(
    std::shared_ptr<feature::Extractor> extractor, std::shared_ptr<const feature::FeatureMatcher> lightglue,
    const feature::SteeredMatcherOptions& estimate, const feature::Steerer& steerer, const std::string& label) {
  if (!extractor || !extractor->has_descriptor())
    throw std::invalid_argument("MakeSteeredLightGlueDeDoDeMethod: needs an extractor with a descriptor");
  if (!lightglue || lightglue->type() != feature::MatcherType::kLightGlue)
    throw std::invalid_argument("MakeSteeredLightGlueDeDoDeMethod: needs a LightGlue matcher");
  estimate.Check();
  return std::make_unique<DeDoDeMethod>(std::move(extractor), std::move(lightglue), estimate, steerer, label);
}

}  // namespace dedode::eval
