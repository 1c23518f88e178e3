// End-to-end feature extraction for one image: resize + normalise (io/image.h), detector
// logits -> keypoints (keypoints.h), descriptor grid -> descriptions (describe.h). This is
// the official detect_from_path + describe_keypoints_from_path on the same resized image,
// with keypoints also returned in original-image pixels.
#pragma once

#include <ATen/core/Tensor.h>
#include <c10/core/Device.h>

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "dedode/feature/keypoints.h"
#include "dedode/io/image.h"
#include "dedode/models/descriptor.h"
#include "dedode/models/detector.h"
#include "dedode/models/precision.h"
#include "dedode/models/stage_times.h"

namespace dedode::feature {

struct ExtractorOptions {
  io::ImageSizeOptions size;                                      // inference size (default 784x784)
  KeypointOptions keypoints;                                      // sampling (default top-10k with coverage)
  c10::Device device = c10::Device(c10::kCPU);                    // cpu or cuda[:N] (util::ParseDevice reads text)
  models::Precision precision = models::Precision::kFloat32;      // fp32 | bf16 (CPU with oneDNN, CUDA) | fp16 (CUDA)
  models::EncoderConv encoder_conv = models::EncoderConv::kAuto;  // how the VGG 3x3 convolutions run
  bool reference_engine = false;  // run the plain module graph (fp32) instead of the fused engine
  bool caching_allocator = true;  // install util::InstallCachingAllocator's defaults on first use (CPU
                                  // inference 3-12x faster per layer; off: libtorch's allocator; see util/allocator.h)
  bool release_module_weights = true;  // fused engine: free the VGG + decoder weights of a module passed in that no
                                       // one else holds (std::move it in; the engine keeps its own copies)
  std::vector<double> scales = {1.0};  // image pyramid: inference sizes relative to `size`, num_keypoints at each
                                       // ({1} = single scale, as official); see Extractor::Extract

  // Throws std::invalid_argument naming the bad option (sizes, keypoints, the device's
  // availability, precision / engine combinations).
  void Check() const;
};

// Whether ExtractorOptions::scales is {1}: one scale, as the official code.
bool IsSingleScale(const std::vector<double>& scales);

// What one image gives: keypoints, their scores and descriptions, and the image size.
struct ImageFeatures {
  at::Tensor keypoints;        // (K, 2) float32 (x, y) pixels of the original image, first pixel centre at (0.5, 0.5)
  at::Tensor scores;           // (K,) float32 keypoint scores (Keypoints::scores), descending (per level)
  at::Tensor descriptions;     // (K, D) float32, undefined without a descriptor
  at::Tensor keypoint_scales;  // (K,) float32: the pyramid level (scale) of each row (ExtractorOptions::scales);
                               // undefined for a single-scale extraction
  int width = 0, height = 0;   // original image size in pixels
};

// The keypoints in normalised coordinates: x_n = 2 x / width - 1 (pixel corners at -1 and 1).
at::Tensor NormalizedKeypoints(const ImageFeatures& features);

// The networks' dense outputs at the prepared image's inference size H x W, before any
// keypoint is sampled (official DeDoDeDetector.detect_dense / forward and
// DeDoDeDescriptor.forward): heat maps, dense matching, sampling at points of your own.
// Pixel (i, j) of a map is the inference image's pixel whose centre is at normalised
// (x, y) = ((2 j + 1) / W - 1, (2 i + 1) / H - 1) (feature/keypoints.h, PixelCentreGrid).
struct DenseFeatures {
  at::Tensor logits;        // (H, W) float32 detector logits (keypoint_logits[0, 0]); undefined without one
  at::Tensor score_map;     // (H, W) float32 softmax of the logits over all pixels (ScoreMap; sums to 1)
  at::Tensor descriptions;  // (D, H, W) float32 description grid (description_grid[0]), undefined without a
                            // descriptor; any memory layout (the fused engine's is channels-last: strides
                            // (1, W D, D)); D x H x W x 4 bytes, 630 MB for B at 784x784
};

// Which dense outputs Extractor::Dense computes, of the networks the extractor has.
struct DenseOptions {
  bool detector = true;    // logits + score_map, when the extractor has a detector
  bool descriptor = true;  // the description grid, when it has a descriptor
  void Check() const;      // nothing to check (booleans; Extractor::Dense refuses a request it cannot serve)
};

// Where the time of one Extract went (wall clock, ms).
struct ExtractionProfile {
  double detect_ms = 0, describe_ms = 0;                  // each network incl. sampling
  models::StageTimes detector_stages, descriptor_stages;  // encoder / decoder split (fused engine)
  double sampling_ms = 0;                                 // score map + top-k
  double describe_sample_ms = 0;  // grid_sample of the descriptions (reference engine, ExtractWithDense's grid;
                                  // otherwise the fused engine samples inside its decoder)
};

// Thread safety: calls on one Extractor (and on its copies, which share the networks)
// may come from several threads; they run one at a time (a mutex per Extractor), each
// with libtorch's intra-op threads, and give the same results as calls from one thread.
// For throughput on many cores, prefer one Extractor with all threads (the default) over
// several concurrent ones: each running Extract holds its own activations and oneDNN
// scratchpad, taken from one process-wide caching allocator (without it the scratchpad is
// one, shared and locked).
class Extractor {
 public:
  // `descriptor` may be empty (detection only); `detector` may be an empty holder
  // (models::DeDoDeDetector(nullptr)) for a description-only extractor (Describe only).
  // Modules moved in (held by no one else)
  // lose their VGG + decoder weights to the fused engine's copies
  // (ExtractorOptions::release_module_weights), also as seen through handles to their
  // submodules kept from before; pass copies to keep using them.
  Extractor(models::DeDoDeDetector detector, std::optional<models::DeDoDeDescriptor> descriptor,
            const ExtractorOptions& options);
  // `profile`, when given, receives the timings (summed over the scales).
  //
  // Multi-scale (options().scales other than {1}): the image is prepared at each scale's
  // inference size (the base size times the scale, sides rounded to a multiple of 8, at
  // least 32) from the decoded original (`image.rgb`, which must be set), and the detector
  // and descriptor run per scale with num_keypoints each. The levels' rows follow one
  // another in the order of `scales`, each sorted by its own score map; keypoints are in
  // pixels of the original image and keypoint_scales says each row's level. The rows of the
  // level of scale 1 are those of a single-scale Extract. Matchers pick one level of each
  // image to match (feature/pyramid_levels.h).
  ImageFeatures Extract(const io::PreparedImage& image, ExtractionProfile* profile = nullptr);
  // The same with other keypoint options for this call (e.g. another num_keypoints).
  ImageFeatures Extract(const io::PreparedImage& image, const KeypointOptions& keypoints,
                        ExtractionProfile* profile = nullptr);
  ImageFeatures ExtractFromPath(const std::string& path, ExtractionProfile* profile = nullptr);
  // Descriptions (K, D) float32 of given keypoints: (K, 2) pixels of the original image
  // (first pixel centre at (0.5, 0.5)), as Extract samples them, at the prepared image's
  // size (options().scales does not apply). Needs a descriptor.
  at::Tensor Describe(const io::PreparedImage& image, const at::Tensor& keypoints);
  // The dense logits, score map and description grid of the prepared image, at its size
  // (options().scales and the keypoint options do not apply). Throws std::invalid_argument
  // when `options` selects none of the networks this extractor has.
  DenseFeatures Dense(const io::PreparedImage& image, const DenseOptions& options = {});
  // A single-scale Extract and, into *dense, the dense outputs `dense_options` selects, with
  // one pass of each network (Extract then Dense runs them twice): the logits and score map
  // are those the keypoints are taken from; with the description grid, the descriptions are
  // sampled from it (bilinear, as the reference engine does; within ~1e-4 of Extract's in
  // the fused engine, which otherwise samples inside its decoder). Throws
  // std::invalid_argument when options().scales is not {1} (call Extract, then Dense) or
  // when `dense_options` selects nothing this extractor has.
  ImageFeatures ExtractWithDense(const io::PreparedImage& image, const DenseOptions& dense_options,
                                 DenseFeatures* dense, ExtractionProfile* profile = nullptr);
  // The same with other keypoint options for this call (e.g. another num_keypoints).
  ImageFeatures ExtractWithDense(const io::PreparedImage& image, const KeypointOptions& keypoints,
                                 const DenseOptions& dense_options, DenseFeatures* dense,
                                 ExtractionProfile* profile = nullptr);
  const ExtractorOptions& options() const;
  // Which engine, dtypes and convolution algorithms run (at the configured inference size),
  // e.g. "detector: encoder fp32 oneDNN (conv 0-11 winograd (...)); decoder bf16 | descriptor: ...".
  std::string EngineSummary() const;
  c10::Device device() const;
  bool has_detector() const;
  bool has_descriptor() const;
  int descriptor_dim() const;  // 0 without a descriptor

 private:
  struct Impl;  // the networks, the fused engines and the lock (copies share it)
  // Extract's body; with `dense` (single scale), also the dense outputs `dense_options` selects.
  ImageFeatures ExtractImpl(const io::PreparedImage& image, const KeypointOptions& keypoints,
                            ExtractionProfile* profile, const DenseOptions* dense_options, DenseFeatures* dense);
  std::shared_ptr<Impl> impl_;
};

}  // namespace dedode::feature
