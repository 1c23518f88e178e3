#include "dedode/feature/extractor.h"

#include <ATen/ATen.h>
#include <ATen/Context.h>
#include <c10/core/InferenceMode.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <mutex>
#include <sstream>
#include <stdexcept>

#include "dedode/feature/describe.h"
#include "dedode/models/fused_net.h"
#include "dedode/models/state_dict.h"
#include "dedode/util/allocator.h"
#include "dedode/util/device.h"
#include "dedode/util/process_stats.h"

namespace dedode::feature {
namespace {

using util::MsSince;

// Frees the parameters and buffers of `m` (and its children): set_data to empty tensors,
// so anything else that shares their storage keeps it.
void DropWeights(torch::nn::Module& m) {
  c10::NoGradGuard no_grad;
  for (at::Tensor& t : m.parameters()) t.set_data(at::empty({0}, t.options()));
  for (at::Tensor& t : m.buffers()) t.set_data(at::empty({0}, t.options()));
}

// An inference side at `scale` times `base`: a multiple of 8, at least 32.
int ScaledSide(int64_t base, double scale) { return std::max(32, int(std::lround(double(base) * scale / 8.0)) * 8); }

void AddStageTimes(models::StageTimes& sum, const models::StageTimes& t) {
  sum.encoder_ms += t.encoder_ms;
  sum.decoder_ms += t.decoder_ms;
  sum.sample_ms += t.sample_ms;
}

std::string ScaleText(double scale) {
  std::ostringstream s;
  s << scale;
  return s.str();
}

// Throws std::invalid_argument naming `who` unless `image` holds a prepared (1, 3, H, W)
// tensor and, with `needs_original_size`, the original image's size.
void CheckPrepared(const io::PreparedImage& image, const std::string& who, bool needs_original_size) {
  if (!image.tensor.defined() || image.tensor.dim() != 4 || image.tensor.size(0) != 1 || image.tensor.size(1) != 3)
    throw std::invalid_argument(who + ": expected a prepared (1, 3, H, W) image, got " +
                                (image.tensor.defined() ? models::ShapeString(image.tensor.sizes()) : "none"));
  if (needs_original_size && (image.orig_width <= 0 || image.orig_height <= 0))
    throw std::invalid_argument(who + ": the prepared image has no original size");
}

}  // namespace

void ExtractorOptions::Check() const {
  size.Check();
  keypoints.Check();
  if (scales.empty() || scales.size() > 8)
    throw std::invalid_argument("scales: expected 1 to 8 pyramid scales, got " + std::to_string(scales.size()));
  for (size_t i = 0; i < scales.size(); ++i) {
    if (!std::isfinite(scales[i]) || scales[i] < 0.125 || scales[i] > 4) {
      std::ostringstream msg;
      msg << "scales: each scale must be in [0.125, 4], got " << scales[i];
      throw std::invalid_argument(msg.str());
    }
    for (size_t j = 0; j < i; ++j)
      if (std::abs(scales[i] - scales[j]) < 1e-6) {
        std::ostringstream msg;
        msg << "scales: " << scales[i] << " is given twice";
        throw std::invalid_argument(msg.str());
      }
  }
  util::CheckDeviceAvailable(device, "extractor");
  if (precision == models::Precision::kFloat16 && !device.is_cuda())
    throw std::invalid_argument("precision fp16 runs on CUDA only (use fp32 or bf16 on the CPU)");
  if (reference_engine && precision != models::Precision::kFloat32)
    throw std::invalid_argument("the reference engine runs fp32 only");
  if (reference_engine && encoder_conv == models::EncoderConv::kWinograd)
    throw std::invalid_argument(
        "the reference engine runs the module graph (ATen convolutions); drop --encoder-conv winograd");
}

bool IsSingleScale(const std::vector<double>& scales) { return scales.size() == 1 && scales[0] == 1.0; }

at::Tensor NormalizedKeypoints(const ImageFeatures& f) {
  if (!f.keypoints.defined() || f.width <= 0 || f.height <= 0)
    throw std::invalid_argument("NormalizedKeypoints: features without keypoints or image size");
  return ToNormalizedCoords(f.keypoints, f.width, f.height);
}

struct Extractor::Impl {
  models::DeDoDeDetector detector;
  std::optional<models::DeDoDeDescriptor> descriptor;
  models::FusedNet fused_detector, fused_descriptor;
  ExtractorOptions options;
  c10::Device device;
  std::mutex mutex;  // serialises Extract / Describe
  Impl(models::DeDoDeDetector d, std::optional<models::DeDoDeDescriptor> e, const ExtractorOptions& o)
      : detector(std::move(d)), descriptor(std::move(e)), options(o), device(o.device) {}
  // The descriptor's full-resolution grid (1, D, H, W) of the engine in use.
  at::Tensor DescriptionGrid(const at::Tensor& x) {
    return options.reference_engine ? (*descriptor)->forward(x) : fused_descriptor.Forward(x);
  }
};

namespace {

// Dense's outputs of one pass, checked and on the CPU (Dense and ExtractWithDense).
void PutDetectorMaps(const at::Tensor& logits, const at::Tensor& score_map, DenseFeatures& out) {
  if (!at::isfinite(logits).all().item<bool>())
    throw std::runtime_error("detector produced non-finite logits (corrupt weights or input?)");
  out.logits = logits[0][0].to(at::kCPU, at::kFloat).contiguous();
  out.score_map = score_map[0].to(at::kCPU, at::kFloat).contiguous();
}

void PutDescriptionGrid(const at::Tensor& grid, DenseFeatures& out) {
  if (!at::isfinite(grid).all().item<bool>())
    throw std::runtime_error("descriptor produced non-finite descriptions (corrupt weights or input?)");
  out.descriptions = grid[0].to(at::kCPU, at::kFloat);
}

}  // namespace

const ExtractorOptions& Extractor::options() const { return impl_->options; }
c10::Device Extractor::device() const { return impl_->device; }
bool Extractor::has_detector() const { return static_cast<bool>(impl_->detector); }
bool Extractor::has_descriptor() const { return impl_->descriptor.has_value(); }
int Extractor::descriptor_dim() const { return impl_->descriptor ? (*impl_->descriptor)->config().num_prototypes : 0; }

Extractor::Extractor(models::DeDoDeDetector detector, std::optional<models::DeDoDeDescriptor> descriptor,
                     const ExtractorOptions& options)
    : impl_(std::make_shared<Impl>(std::move(detector), std::move(descriptor), options)) {
  Impl& m = *impl_;
  m.options.Check();
  if (!m.detector && !m.descriptor) throw std::invalid_argument("Extractor: neither a detector nor a descriptor");
  if (m.descriptor && !*m.descriptor) throw std::invalid_argument("Extractor: empty descriptor module");
  if (m.options.caching_allocator && m.device.is_cpu()) util::EnsureCachingAllocator();
  const models::Precision precision = m.options.precision;
  const models::EncoderConv encoder = m.options.encoder_conv;
  if (m.options.reference_engine) {
    if (m.detector) {
      m.detector->to(m.device);
      m.detector->eval();
    }
    if (m.descriptor) {
      (*m.descriptor)->to(m.device);
      (*m.descriptor)->eval();
    }
  } else {
    if (m.detector) m.fused_detector = models::FusedNet::FromDetector(*m.detector, precision, m.device, encoder);
    if (m.descriptor)
      m.fused_descriptor = models::FusedNet::FromDescriptor(**m.descriptor, precision, m.device, encoder);
    // The fused engine holds its own (BN-folded, re-laid-out) copies of the VGG and decoder
    // weights. A module this extractor alone holds can never run its module graph again, so
    // those originals are freed (L + B: 112 MB that the first image's activations reuse
    // instead of faulting in fresh pages). DINOv2 (descriptor G) stays: the engine runs it.
    if (m.options.release_module_weights) {
      if (m.detector && m.detector.ptr().use_count() == 1) {
        DropWeights(*m.detector->encoder);
        DropWeights(*m.detector->decoder);
      }
      if (m.descriptor && m.descriptor->ptr().use_count() == 1) {
        DropWeights(*(*m.descriptor)->vgg);
        DropWeights(*(*m.descriptor)->decoder);
      }
    }
  }
}

std::string Extractor::EngineSummary() const {
  const Impl& m = *impl_;
  if (m.options.reference_engine) return "reference engine (module graph, fp32)";
  const int64_t h = m.options.size.height, w = m.options.size.width;
  std::string s = m.detector ? "detector: " + m.fused_detector.EngineSummary(h, w) : "no detector";
  if (m.descriptor) s += " | descriptor: " + m.fused_descriptor.EngineSummary(h, w);
  return s;
}

ImageFeatures Extractor::Extract(const io::PreparedImage& image, ExtractionProfile* profile) {
  return Extract(image, impl_->options.keypoints, profile);
}

ImageFeatures Extractor::Extract(const io::PreparedImage& image, const KeypointOptions& keypoints,
                                 ExtractionProfile* profile) {
  return ExtractImpl(image, keypoints, profile, nullptr, nullptr);
}

ImageFeatures Extractor::ExtractWithDense(const io::PreparedImage& image, const DenseOptions& dense_options,
                                          DenseFeatures* dense, ExtractionProfile* profile) {
  return ExtractWithDense(image, impl_->options.keypoints, dense_options, dense, profile);
}

ImageFeatures Extractor::ExtractWithDense(const io::PreparedImage& image, const KeypointOptions& keypoints,
                                          const DenseOptions& dense_options, DenseFeatures* dense,
                                          ExtractionProfile* profile) {
  dense_options.Check();
  if (!dense) throw std::invalid_argument("Extractor::ExtractWithDense: no DenseFeatures to fill (null)");
  if (!IsSingleScale(impl_->options.scales))
    throw std::invalid_argument(
        "Extractor::ExtractWithDense: single-scale extraction only (the dense outputs are at the prepared size); "
        "with scales, call Extract, then Dense");
  if (!dense_options.detector && !(dense_options.descriptor && has_descriptor()))
    throw std::invalid_argument(std::string("Extractor::ExtractWithDense: no dense output to compute (asked for ") +
                                (dense_options.descriptor ? "the descriptor's grid, and this extractor has none"
                                                          : "neither the maps nor the grid") +
                                "); call Extract");
  *dense = DenseFeatures();
  return ExtractImpl(image, keypoints, profile, &dense_options, dense);
}

ImageFeatures Extractor::ExtractImpl(const io::PreparedImage& image, const KeypointOptions& keypoints,
                                     ExtractionProfile* profile, const DenseOptions* dense_options,
                                     DenseFeatures* dense) {
  Impl& m = *impl_;
  keypoints.Check();
  if (!m.detector) throw std::invalid_argument("Extractor::Extract: this extractor has no detector (Describe only)");
  std::lock_guard<std::mutex> lock(m.mutex);
  c10::InferenceMode guard;
  CheckPrepared(image, "Extractor::Extract", true);
  ExtractionProfile local;
  ExtractionProfile& p = profile ? *profile : local;
  p = ExtractionProfile();
  ImageFeatures f;
  f.width = image.orig_width;
  f.height = image.orig_height;
  const bool single = IsSingleScale(m.options.scales);
  if (!single && image.rgb.empty())
    throw std::invalid_argument(
        "Extractor::Extract: multi-scale extraction (scales) needs the decoded image (PreparedImage::rgb)");
  const int64_t base_h = image.tensor.size(2), base_w = image.tensor.size(3);
  // Per scale: its inference size (num_keypoints at every level).
  struct Level {
    double scale;
    int64_t w, h;
  };
  std::vector<Level> levels;
  for (double s : m.options.scales)
    levels.push_back(Level{s, s == 1.0 ? base_w : ScaledSide(base_w, s), s == 1.0 ? base_h : ScaledSide(base_h, s)});
  for (const Level& l : levels)
    if (keypoints.num_keypoints > l.w * l.h)
      throw std::invalid_argument("num_keypoints = " + std::to_string(keypoints.num_keypoints) +
                                  (single ? "" : " (at scale " + ScaleText(l.scale) + ")") + " exceeds the " +
                                  std::to_string(l.w * l.h) + " pixels of the " + std::to_string(l.w) + "x" +
                                  std::to_string(l.h) + " inference image");
  std::vector<at::Tensor> normalized, scores, descriptions, level_of;
  for (const Level& l : levels) {
    const at::Tensor x = (l.w == base_w && l.h == base_h
                              ? image.tensor
                              : io::PrepareImage(image.rgb, io::ImageSizeOptions{int(l.w), int(l.h), false}).tensor)
                             .to(m.device);
    const KeypointOptions& ko = keypoints;
    models::StageTimes det_stages, desc_stages;
    auto t0 = util::Clock::now();
    at::Tensor logits = m.options.reference_engine ? m.detector->forward(x) : m.fused_detector.Forward(x, &det_stages);
    const auto ts = util::Clock::now();
    const at::Tensor score_map = ScoreMap(logits);
    Keypoints k = SampleKeypoints(score_map, ko);
    p.sampling_ms += MsSince(ts);
    if (dense && dense_options->detector) PutDetectorMaps(logits, score_map, *dense);
    if (!at::isfinite(k.scores).all().item<bool>())
      throw std::runtime_error("detector produced non-finite scores (corrupt weights or input?)");
    p.detect_ms += MsSince(t0);
    AddStageTimes(p.detector_stages, det_stages);
    scores.push_back(k.scores[0]);
    normalized.push_back(k.normalized[0]);
    level_of.push_back(at::full({keypoints.num_keypoints}, float(l.scale), at::TensorOptions().dtype(at::kFloat)));
    if (m.descriptor) {
      t0 = util::Clock::now();
      at::Tensor d;
      if (m.options.reference_engine || (dense && dense_options->descriptor)) {
        const at::Tensor grid = m.DescriptionGrid(x);
        const auto tg = util::Clock::now();
        d = SampleDescriptions(grid, k.normalized)[0];
        p.describe_sample_ms += MsSince(tg);
        if (dense && dense_options->descriptor) PutDescriptionGrid(grid, *dense);
      } else {
        // Sampled inside the engine (no full-resolution grid); timed as decoder time.
        d = m.fused_descriptor.Describe(x, k.normalized, &desc_stages)[0];
      }
      if (!at::isfinite(d).all().item<bool>())
        throw std::runtime_error("descriptor produced non-finite descriptions (corrupt weights or input?)");
      p.describe_ms += MsSince(t0);
      AddStageTimes(p.descriptor_stages, desc_stages);
      descriptions.push_back(d);
    }
  }
  if (single) {
    f.scores = scores[0].to(at::kCPU);
    f.keypoints = ToPixelCoords(normalized[0].to(at::kCPU), f.width, f.height);
    if (m.descriptor) f.descriptions = descriptions[0].to(at::kCPU);
    return f;
  }
  // The levels one after the other, in the order of `scales`.
  f.scores = at::cat(scores).to(at::kCPU);
  f.keypoints = ToPixelCoords(at::cat(normalized).to(at::kCPU), f.width, f.height);
  f.keypoint_scales = at::cat(level_of);
  if (m.descriptor) f.descriptions = at::cat(descriptions).to(at::kCPU);
  return f;
}

at::Tensor Extractor::Describe(const io::PreparedImage& image, const at::Tensor& keypoints) {
  Impl& m = *impl_;
  std::lock_guard<std::mutex> lock(m.mutex);
  c10::InferenceMode guard;
  if (!m.descriptor) throw std::invalid_argument("Extractor::Describe: this extractor has no descriptor");
  CheckPrepared(image, "Extractor::Describe", true);
  if (!keypoints.defined() || keypoints.dim() != 2 || keypoints.size(1) != 2)
    throw std::invalid_argument("Extractor::Describe: keypoints must be (K, 2), got " +
                                (keypoints.defined() ? models::ShapeString(keypoints.sizes()) : "none"));
  const at::Tensor x = image.tensor.to(m.device);
  if (keypoints.size(0) == 0) return at::empty({0, int64_t(m.descriptor.value()->config().num_prototypes)});
  const at::Tensor n = ToNormalizedCoords(keypoints.to(at::kCPU, at::kFloat), image.orig_width, image.orig_height)
                           .unsqueeze(0)
                           .to(m.device);
  at::Tensor d = m.options.reference_engine ? SampleDescriptions((*m.descriptor)->forward(x), n)
                                            : m.fused_descriptor.Describe(x, n);
  return d[0].to(at::kCPU);
}

void DenseOptions::Check() const {}

DenseFeatures Extractor::Dense(const io::PreparedImage& image, const DenseOptions& options) {
  options.Check();
  Impl& m = *impl_;
  const bool detect = options.detector && m.detector;
  const bool describe = options.descriptor && m.descriptor.has_value();
  if (!detect && !describe)
    throw std::invalid_argument(std::string("Extractor::Dense: nothing to compute (asked for ") +
                                (options.detector && options.descriptor ? "detector and descriptor"
                                 : options.detector                     ? "the detector"
                                 : options.descriptor                   ? "the descriptor"
                                                                        : "neither") +
                                "; this extractor has " +
                                (m.detector ? (m.descriptor ? "both" : "a detector only") : "a descriptor only") + ")");
  std::lock_guard<std::mutex> lock(m.mutex);
  c10::InferenceMode guard;
  CheckPrepared(image, "Extractor::Dense", false);
  const at::Tensor x = image.tensor.to(m.device);
  DenseFeatures out;
  if (detect) {
    const at::Tensor logits = m.options.reference_engine ? m.detector->forward(x) : m.fused_detector.Forward(x);
    PutDetectorMaps(logits, ScoreMap(logits), out);
  }
  if (describe) PutDescriptionGrid(m.DescriptionGrid(x), out);
  return out;
}

ImageFeatures Extractor::ExtractFromPath(const std::string& path, ExtractionProfile* profile) {
  const Impl& m = *impl_;
  return Extract(io::PrepareImage(path, m.options.size), profile);
}

}  // namespace dedode::feature
