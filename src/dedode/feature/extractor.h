// End-to-end feature extraction for one image: resize + normalise (io/image.h), detector
// logits -> keypoints (keypoints.h), descriptor grid -> descriptions (describe.h). This is
// the official detect_from_path + describe_keypoints_from_path on the same resized image,
// with keypoints also returned in original-image pixels.
#pragma once

#include <ATen/core/Tensor.h>
#include <c10/core/Device.h>

#include <optional>
#include <string>

#include "dedode/feature/keypoints.h"
#include "dedode/io/image.h"
#include "dedode/models/descriptor.h"
#include "dedode/models/detector.h"
#include "dedode/models/fused_net.h"

namespace dedode::feature {

struct ExtractorOptions {
  io::ImageSizeOptions size;     // inference size (default 784x784)
  KeypointOptions keypoints;     // sampling options (default top-10k with coverage)
  std::string device = "cpu";    // "cpu", "cuda", "cuda:1", ...
  std::string precision = "fp32";  // fp32 | bf16 (CPU with oneDNN, CUDA) | fp16 (CUDA)
  std::string encoder_conv = "auto";  // auto | direct | winograd: VGG 3x3 convolutions (models::EncoderConv)
  bool reference_engine = false; // run the plain module graph instead of the fused engine
};

struct ImageFeatures {
  at::Tensor keypoints;        // (K, 2) float32 pixels of the original image (x, y)
  at::Tensor normalized;       // (K, 2) float32 normalised coordinates in [-1, 1]
  at::Tensor scores;           // (K,) detector confidence
  at::Tensor descriptions;     // (K, D) float32, undefined without a descriptor
  int width = 0, height = 0;   // original image size
  double detect_ms = 0, describe_ms = 0;  // wall time of each network (incl. sampling)
  models::StageTimes detector_stages, descriptor_stages;  // encoder / decoder split (fused engine)
  double sampling_ms = 0;      // score map + top-k
  double describe_sample_ms = 0;  // grid_sample of the descriptions (reference engine; the fused
                                  // engine samples inside its decoder)
};

class Extractor {
 public:
  // `descriptor` may be empty (detection only).
  Extractor(models::DeDoDeDetector detector, std::optional<models::DeDoDeDescriptor> descriptor,
            const ExtractorOptions& options);
  ImageFeatures Extract(const io::PreparedImage& image);
  ImageFeatures ExtractFromPath(const std::string& path);
  const ExtractorOptions& options() const { return options_; }
  // Which engine, dtypes and convolution algorithms run (at the configured inference size),
  // e.g. "detector: encoder fp32 oneDNN (conv 0-11 winograd (...)); decoder bf16 | descriptor: ...".
  std::string EngineSummary() const;
  c10::Device device() const { return device_; }

 private:
  models::DeDoDeDetector detector_;
  std::optional<models::DeDoDeDescriptor> descriptor_;
  models::FusedNet fused_detector_, fused_descriptor_;
  ExtractorOptions options_;
  c10::Device device_;
};

// Parses "cpu" / "cuda[:N]"; a CUDA device without CUDA support is a clear error.
c10::Device ParseDevice(const std::string& name);

}  // namespace dedode::feature
