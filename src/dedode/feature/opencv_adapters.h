// DeDoDe where OpenCV code expects its own interfaces: a cv::Feature2D (detect, compute,
// detectAndCompute) and cv::DescriptorMatchers (mutual dual-softmax with a threshold, and
// LightGlue, which also needs the keypoints and image sizes: setKeypoints).
// Keypoints are in OpenCV's pixel convention (first pixel centre at (0, 0)), i.e. dedode's
// minus 0.5; KeyPoint::response is the detector score, KeyPoint::size a nominal 8 px (one
// stride-8 cell; 8 / scale for a pyramid level, ExtractorOptions::scales), angle -1. With a
// pyramid, compute() on given keypoints describes them at the base size, and the
// DescriptorMatchers match all levels at once (they see no levels): for scale changes use
// feature::FeatureMatcher on the ImageFeatures (feature/pyramid_levels.h). Images are OpenCV's 8- or
// 16-bit BGR or grey (BGRA: alpha dropped). Descriptors are CV_32F rows.
#pragma once

#include <opencv2/features2d.hpp>

#include <memory>
#include <vector>

#include "dedode/feature/extractor.h"
#include "dedode/feature/lightglue_matcher.h"
#include "dedode/feature/matcher.h"

namespace dedode::feature {

class DeDoDeFeature2D : public cv::Feature2D {
 public:
  // `extractor` needs a descriptor for compute / detectAndCompute.
  static cv::Ptr<DeDoDeFeature2D> create(std::shared_ptr<Extractor> extractor);
  explicit DeDoDeFeature2D(std::shared_ptr<Extractor> extractor);

  // Keypoints where `mask` (CV_8U, image size; empty = all) is non-zero are kept, after the
  // top-k (so fewer than num_keypoints may remain); without useProvidedKeypoints they are
  // sorted by descending score.
  void detectAndCompute(cv::InputArray image, cv::InputArray mask, std::vector<cv::KeyPoint>& keypoints,
                        cv::OutputArray descriptors, bool useProvidedKeypoints = false) override;
  int descriptorSize() const override;
  int descriptorType() const override { return CV_32F; }
  int defaultNorm() const override { return cv::NORM_L2; }
  cv::String getDefaultName() const override { return "Feature2D.DeDoDe"; }

 private:
  std::shared_ptr<Extractor> extractor_;
};

// The part of cv::DescriptorMatcher both matchers share: match / knnMatch with k = 1 give
// the mutual matches of the query against the single train set (DMatch::distance = 1 - the
// match's probability or score); a query without a match gets none (knnMatch: an empty row
// unless compactResult). Masks, k > 1, radiusMatch and several train sets are refused with
// cv::Exception.
class MutualDescriptorMatcher : public cv::DescriptorMatcher {
 public:
  bool isMaskSupported() const override { return false; }

 protected:
  // query (N, D), train (M, D) float32 rows; both non-empty.
  virtual Matches MatchRows(const at::Tensor& query, const at::Tensor& train) const = 0;
  virtual const char* Name() const = 0;
  void knnMatchImpl(cv::InputArray queryDescriptors, std::vector<std::vector<cv::DMatch>>& matches, int k,
                    cv::InputArrayOfArrays masks = cv::noArray(), bool compactResult = false) override;
  void radiusMatchImpl(cv::InputArray queryDescriptors, std::vector<std::vector<cv::DMatch>>& matches,
                       float maxDistance, cv::InputArrayOfArrays masks = cv::noArray(),
                       bool compactResult = false) override;
};

// Over DualSoftmaxMatch (options: inv_temp, threshold, normalise).
class DualSoftmaxDescriptorMatcher : public MutualDescriptorMatcher {
 public:
  static cv::Ptr<DualSoftmaxDescriptorMatcher> create(const MatcherOptions& options = {});
  explicit DualSoftmaxDescriptorMatcher(const MatcherOptions& options = {});
  cv::Ptr<cv::DescriptorMatcher> clone(bool emptyTrainData = false) const override;

 protected:
  Matches MatchRows(const at::Tensor& query, const at::Tensor& train) const override;
  const char* Name() const override { return "DualSoftmaxDescriptorMatcher"; }

 private:
  MatcherOptions options_;
};

// Over LightGlueMatcher. LightGlue needs each side's keypoints (OpenCV convention, one per
// descriptor row, in order) and image size: setKeypoints before match; a count that does
// not fit the descriptor rows is refused.
class LightGlueDescriptorMatcher : public MutualDescriptorMatcher {
 public:
  static cv::Ptr<LightGlueDescriptorMatcher> create(std::shared_ptr<const LightGlueMatcher> matcher);
  explicit LightGlueDescriptorMatcher(std::shared_ptr<const LightGlueMatcher> matcher);
  void setKeypoints(const std::vector<cv::KeyPoint>& query, cv::Size query_image,
                    const std::vector<cv::KeyPoint>& train, cv::Size train_image);
  cv::Ptr<cv::DescriptorMatcher> clone(bool emptyTrainData = false) const override;

 protected:
  Matches MatchRows(const at::Tensor& query, const at::Tensor& train) const override;
  const char* Name() const override { return "LightGlueDescriptorMatcher"; }

 private:
  std::shared_ptr<const LightGlueMatcher> matcher_;
  at::Tensor query_kpts_, train_kpts_;  // dedode pixels (OpenCV's + 0.5)
  cv::Size query_size_, train_size_;
};

}  // namespace dedode::feature
