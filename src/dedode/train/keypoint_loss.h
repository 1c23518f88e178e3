// The DeDoDe detector objective (official DeDoDe/detectors/keypoint_loss.py,
// KeyPointLoss.supervised_loss; paper Sec. 3 of DeDoDe and the v2 changes of
// ../shared/papers/dedode_v2.tex):
//   L = joint negative log-likelihood + matchability_weight * coverage term, where
//   - joint NLL: for each direction (A->B and B->A) the detector's softmax over the valid
//     pixels of A and the softmax of B's logits warped into A (bicubic) are both pushed
//     towards a target made of the top-k pixels of their detached joint posterior plus
//     detection_weight x smoothed prior-detection images (A's own and B's warped into A);
//   - coverage (matchability): cross-entropy between the 51-tap smoothed keypoint
//     distribution and the smoothed has-depth mask (minus its entropy).
// v2 switches: `nms_size` (3x3 non-maxima of the target posterior removed before top-k)
// and `topk_per_pair` (the k-th value is found per image instead of over the batch).
// Like the official code, the k-th value is selected with a strict '>' (k - 1 pixels
// per group) and the Gaussian blurs keep the official kernel/padding pairing.
#pragma once

#include <ATen/core/Tensor.h>

#include <cmath>
#include <cstdint>

#include "dedode/train/gt_warp.h"
#include "dedode/train/pair_batch.h"

namespace dedode::train {

struct KeyPointLossOptions {
  int smoothing_size = 51;                       // taps of the coverage blur (official 51)
  int64_t num_matches = 1024;                    // k: target pixels per image
  int nms_size = 3;                              // NMS window on the target posterior (v2: 3; 0 = off, v1)
  bool topk_per_pair = true;                     // k-th value per image (v2) instead of over the batch (v1)
  double matchability_weight = 1.0;              // weight of the coverage term
  double detection_weight = 50.0;                // weight of the prior detections in the target
  double relative_depth_error_threshold = 0.05;  // depth consistency of the GT warp
  bool compute_inliers = true;                   // compute the inlier metric (costs an 8k x 8k cdist per pair)
  int64_t inlier_samples = 8192;                 // top-k points per image for the inlier metric (4 x 2048)
  double inlier_threshold = 0.01;                // normalised distance for the inlier metric

  static KeyPointLossOptions V1();  // official DeDoDe v1: no NMS, batch top-k
  static KeyPointLossOptions V2();  // DeDoDe v2: NMS 3, per-pair top-k
  void Check() const;
};

struct KeyPointLossResult {
  at::Tensor loss;               // scalar, differentiable: nll_term + matchability_weight * matchability_term
  at::Tensor nll_term;           // joint NLL, summed over the batch (official), differentiable
  at::Tensor matchability_term;  // coverage term, averaged over the images, differentiable
  double joint_nll = 0;          // value of the joint NLL term
  double matchability = 0;       // value of the coverage term
  double percent_inliers = NAN;  // (NaN when not computed) share of A's top points whose GT warp lands within
                                 // inlier_threshold of one of B's (official tracked metric)
};

// The dense ground-truth warp of a batch on the H x W grid (train/gt_warp.h): from the
// homography when the batch has one, else from depth + pose with the given depth
// consistency. b_to_a: the B -> A direction (inverse homography / inverse pose).
GtWarp BatchGtWarp(const PairBatch& batch, int64_t height, int64_t width, double relative_depth_error_threshold,
                   bool b_to_a = false);

// logits: (2B, 1, H, W) keypoint logits for [A_0..A_{B-1}, B_0..B_{B-1}] (the detector
// run on cat(im_A, im_B)). Depth, K and detections of `batch` must be at H x W or be
// consistent with it (K at the depth resolution, detections at H x W pixels).
KeyPointLossResult KeyPointLoss(const at::Tensor& logits, const PairBatch& batch, const KeyPointLossOptions& options);

// The inlier metric alone: keypoint distributions p_A, p_B (B, H, W), the GT warp A->B
// (B, H, W, 4) and its validity (B, H, W). Returns NaN when no sampled point is valid.
double PercentInliers(const at::Tensor& p_A, const at::Tensor& p_B, const at::Tensor& warp_A_to_B,
                      const at::Tensor& valid_A_to_B, int64_t samples, double threshold);

// The same share for given keypoints kpts_A (B, K, 2), kpts_B (B, M, 2) (normalised):
// the mean over all pairs' valid points (NaN when none is valid).
double KeypointInlierShare(const at::Tensor& kpts_A, const at::Tensor& kpts_B, const at::Tensor& warp_A_to_B,
                           const at::Tensor& valid_A_to_B, double threshold);

}  // namespace dedode::train
