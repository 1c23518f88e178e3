#include "dedode/feature/extractor.h"

#include <ATen/ATen.h>
#include <ATen/Context.h>
#include <c10/core/InferenceMode.h>

#include <chrono>
#include <stdexcept>

#include "dedode/feature/describe.h"
#include "dedode/util/stopwatch.h"

namespace dedode::feature {
namespace {

using util::MsSince;

}  // namespace

c10::Device ParseDevice(const std::string& name) {
  c10::Device d(c10::kCPU);
  try {
    d = c10::Device(name);
  } catch (const std::exception&) {
    throw std::invalid_argument("unknown device '" + name + "' (use cpu or cuda[:N])");
  }
  if (d.is_cuda() && !at::hasCUDA())
    throw std::invalid_argument("device '" + name + "' requested but this libtorch has no CUDA support "
                                "(or no GPU is visible); use --device cpu");
  if (!d.is_cpu() && !d.is_cuda()) throw std::invalid_argument("unsupported device '" + name + "'");
  return d;
}

Extractor::Extractor(models::DeDoDeDetector detector, std::optional<models::DeDoDeDescriptor> descriptor,
                     const ExtractorOptions& options)
    : detector_(std::move(detector)), descriptor_(std::move(descriptor)), options_(options),
      device_(ParseDevice(options.device)) {
  options_.keypoints.Check();
  const models::Precision precision = models::ParsePrecision(options_.precision);
  const models::EncoderConv encoder = models::ParseEncoderConv(options_.encoder_conv);
  if (options_.reference_engine) {
    if (precision != models::Precision::kFloat32)
      throw std::invalid_argument("the reference engine runs fp32 only");
    if (encoder == models::EncoderConv::kWinograd)
      throw std::invalid_argument("the reference engine runs the module graph (ATen convolutions); drop --encoder-conv winograd");
    detector_->to(device_);
    detector_->eval();
    if (descriptor_) {
      (*descriptor_)->to(device_);
      (*descriptor_)->eval();
    }
  } else {
    fused_detector_ = models::FusedNet::FromDetector(*detector_, precision, device_, encoder);
    if (descriptor_) fused_descriptor_ = models::FusedNet::FromDescriptor(**descriptor_, precision, device_, encoder);
  }
}

std::string Extractor::EngineSummary() const {
  if (options_.reference_engine) return "reference engine (module graph, fp32)";
  const int64_t h = options_.size.height, w = options_.size.width;
  std::string s = "detector: " + fused_detector_.EngineSummary(h, w);
  if (descriptor_) s += " | descriptor: " + fused_descriptor_.EngineSummary(h, w);
  return s;
}

ImageFeatures Extractor::Extract(const io::PreparedImage& image) {
  c10::InferenceMode guard;
  ImageFeatures f;
  f.width = image.orig_width;
  f.height = image.orig_height;
  at::Tensor x = image.tensor.to(device_);
  const int64_t pixels = x.size(2) * x.size(3);
  if (options_.keypoints.num_keypoints > pixels)
    throw std::invalid_argument("num_keypoints = " + std::to_string(options_.keypoints.num_keypoints) +
                                " exceeds the " + std::to_string(pixels) + " pixels of the " +
                                std::to_string(x.size(3)) + "x" + std::to_string(x.size(2)) +
                                " inference image");
  auto t0 = util::Clock::now();
  at::Tensor logits = options_.reference_engine ? detector_->forward(x) : fused_detector_.Forward(x, &f.detector_stages);
  const auto ts = util::Clock::now();
  Keypoints k = SampleKeypoints(ScoreMap(logits), options_.keypoints);
  f.sampling_ms = MsSince(ts);
  if (!at::isfinite(k.confidence).all().item<bool>())
    throw std::runtime_error("detector produced non-finite scores (corrupt weights or input?)");
  f.detect_ms = MsSince(t0);
  f.normalized = k.normalized[0].to(at::kCPU);
  f.scores = k.confidence[0].to(at::kCPU);
  f.keypoints = ToPixelCoords(f.normalized, f.width, f.height);
  if (descriptor_) {
    t0 = util::Clock::now();
    if (options_.reference_engine) {
      at::Tensor grid = (*descriptor_)->forward(x);
      const auto tg = util::Clock::now();
      f.descriptions = SampleDescriptions(grid, k.normalized)[0].to(at::kCPU);
      f.describe_sample_ms = MsSince(tg);
    } else {
      // Sampled inside the engine (no full-resolution grid); timed as decoder time.
      f.descriptions = fused_descriptor_.Describe(x, k.normalized, &f.descriptor_stages)[0].to(at::kCPU);
    }
    if (!at::isfinite(f.descriptions).all().item<bool>())
      throw std::runtime_error("descriptor produced non-finite descriptions (corrupt weights or input?)");
    f.describe_ms = MsSince(t0);
  }
  return f;
}

ImageFeatures Extractor::ExtractFromPath(const std::string& path) {
  return Extract(io::PrepareImage(path, options_.size));
}

}  // namespace dedode::feature
