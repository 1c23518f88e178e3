// The compiled part of the Python package dedode_cpp (python/dedode_cpp/: the official
// package's and kornia's shapes are written in Python on top of this). Everything here
// takes and returns numpy arrays and plain Python values; the networks run with the GIL
// released, so one Extractor / Matcher serves several Python threads (the Extractor runs
// their calls one at a time, feature/extractor.h). C++ errors arrive as Python exceptions
// with the same message: dedode::FileNotFound -> FileNotFoundError,
// std::invalid_argument -> ValueError, pybind11::type_error -> TypeError, the rest ->
// RuntimeError. Coordinates are dedode's: keypoints in pixels of the original image,
// first pixel centre at (0.5, 0.5) (feature/extractor.h, io/image.h).
#include <ATen/ATen.h>
#include <opencv2/imgproc.hpp>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <cstring>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "dedode/feature/draw_matches.h"
#include "dedode/feature/extractor.h"
#include "dedode/feature/feature_matcher.h"
#include "dedode/feature/matcher.h"
#include "dedode/feature/steered_feature_matcher.h"
#include "dedode/feature/steerer.h"
#include "dedode/io/image.h"
#include "dedode/models/load_preset.h"
#include "dedode/models/weights.h"
#include "dedode/python/arrays.h"
#include "dedode/util/device.h"
#include "dedode/util/errors.h"
#include "dedode/util/process_stats.h"

namespace py = pybind11;
using namespace pybind11::literals;

namespace dedode::python {

namespace {

bool IsPath(const py::handle& h) { return py::isinstance<py::str>(h) || py::hasattr(h, "__fspath__"); }

std::string PathOf(const py::handle& h) {
  return py::str(py::module_::import("os").attr("fsdecode")(py::module_::import("os").attr("fspath")(h)));
}

// None -> "", a str or os.PathLike -> its text.
std::string NameOrEmpty(const py::object& o, const char* what) {
  if (o.is_none()) return "";
  if (!IsPath(o)) throw py::type_error(std::string(what) + ": expected a name, a path or None");
  return PathOf(o);
}

// A path (decoded with the GIL released) or an array (copied with the GIL held, resized
// without it).
// `prepare_ms`, when given, receives the time of decoding / resizing / normalising (not
// the copy out of numpy, which counts as the binding's own cost).
io::PreparedImage Prepare(const py::handle& image, const io::ImageSizeOptions& size, bool bgr,
                          double* prepare_ms = nullptr) {
  io::PreparedImage p;
  if (IsPath(image)) {
    const std::string path = PathOf(image);
    py::gil_scoped_release release;
    const auto t0 = util::Clock::now();
    p = io::PrepareImage(path, size);
    if (prepare_ms) *prepare_ms = util::MsSince(t0);
    return p;
  }
  const cv::Mat rgb = NumpyToRgb(image, bgr);
  py::gil_scoped_release release;
  const auto t0 = util::Clock::now();
  p = io::PrepareImage(rgb, size);
  if (prepare_ms) *prepare_ms = util::MsSince(t0);
  return p;
}

// An RGB image for drawing or writing as 8-bit: float [0, 1] images scaled to 0-255.
cv::Mat EightBitOrAsIs(cv::Mat rgb) {
  if (rgb.depth() == CV_32F) rgb.convertTo(rgb, CV_8UC3, 255.0);
  return rgb;
}

// An already normalised (1, 3, H, W) float array (the official read_image's output) as a
// prepared image whose original size is `orig_width` x `orig_height`.
io::PreparedImage PreparedFromTensor(const py::handle& tensor, int orig_width, int orig_height) {
  auto c = py::array_t<float, py::array::c_style | py::array::forcecast>::ensure(tensor);
  if (!c) throw py::type_error("image tensor: expected a float array of shape (1, 3, H, W)");
  if (c.ndim() != 4 || c.shape(0) != 1 || c.shape(1) != 3 || c.shape(2) < 8 || c.shape(3) < 8)
    throw std::invalid_argument("image tensor: expected shape (1, 3, H, W) with H, W >= 8, got ndim " +
                                std::to_string(c.ndim()));
  if (orig_width <= 0 || orig_height <= 0)
    throw std::invalid_argument("image tensor: the original size must be positive, got " + std::to_string(orig_width) +
                                "x" + std::to_string(orig_height));
  io::PreparedImage p;
  p.tensor = at::empty({1, 3, int64_t(c.shape(2)), int64_t(c.shape(3))}, at::kFloat);
  std::memcpy(p.tensor.data_ptr<float>(), c.data(), size_t(p.tensor.numel()) * sizeof(float));
  if (!at::isfinite(p.tensor).all().item<bool>()) throw std::invalid_argument("image tensor: holds NaN or inf");
  p.orig_width = orig_width;
  p.orig_height = orig_height;
  return p;
}

py::dict FeaturesDict(const feature::ImageFeatures& f) {
  py::dict d;
  d["keypoints"] = TensorToNumpy(f.keypoints);
  d["scores"] = TensorToNumpy(f.scores);
  d["descriptions"] = f.descriptions.defined() ? py::object(TensorToNumpy(f.descriptions)) : py::object(py::none());
  if (f.keypoint_scales.defined()) d["keypoint_scales"] = TensorToNumpy(f.keypoint_scales);
  d["width"] = f.width;
  d["height"] = f.height;
  return d;
}

class PyExtractor {
 public:
  PyExtractor(const py::object& detector, const py::object& descriptor, int64_t num_keypoints, int width, int height,
              bool keep_aspect, const std::string& device, const std::string& precision, bool increase_coverage,
              bool remove_borders, bool use_nms, bool download, const std::string& dinov2, bool reference_engine,
              bool caching_allocator, const std::vector<double>& scales) {
    const std::string det_name = NameOrEmpty(detector, "detector");
    const std::string desc_name = NameOrEmpty(descriptor, "descriptor");
    if (det_name.empty() && desc_name.empty())
      throw std::invalid_argument("Extractor: give a detector, a descriptor or both (both are None)");
    feature::ExtractorOptions o;
    o.size.width = width;
    o.size.height = height;
    o.size.keep_aspect = keep_aspect;
    o.keypoints.num_keypoints = num_keypoints;
    o.keypoints.increase_coverage = increase_coverage;
    o.keypoints.remove_borders = remove_borders;
    o.keypoints.use_nms = use_nms;
    o.device = util::ParseDevice(device);
    o.precision = models::ParsePrecision(precision);
    o.reference_engine = reference_engine;
    o.caching_allocator = caching_allocator;
    o.scales = scales;
    o.Check();  // before the weights load: a bad option fails fast
    py::gil_scoped_release release;
    models::ResolvedModel det, desc;
    if (!det_name.empty()) det = models::ResolveModel(det_name, models::NetworkKind::kDetector, download);
    if (!desc_name.empty()) desc = models::ResolveModel(desc_name, models::NetworkKind::kDescriptor, download);
    fallback_note_ = models::FallbackNote(det, desc);
    detector_path_ = det.path;
    descriptor_path_ = desc.path;
    models::PresetOptions po;
    po.dinov2 = dinov2;
    po.download = download;
    po.announce_fallback = false;  // the Python side warns with fallback_note
    models::DeDoDeDetector d(nullptr);
    if (!det.path.empty()) d = models::LoadDetectorPreset(det.path, po);
    std::optional<models::DeDoDeDescriptor> e;
    if (!desc.path.empty()) e = models::LoadDescriptorPreset(desc.path, po);
    extractor_ = std::make_unique<feature::Extractor>(std::move(d), std::move(e), o);
  }

  py::dict Extract(const py::handle& image, std::optional<int64_t> num_keypoints, bool bgr) {
    double prepare_ms = 0;
    const io::PreparedImage p = Prepare(image, extractor_->options().size, bgr, &prepare_ms);
    py::dict d = ExtractPrepared(p, num_keypoints);
    d["prepare_ms"] = prepare_ms;
    return d;
  }

  py::dict ExtractTensor(const py::handle& tensor, int orig_width, int orig_height,
                         std::optional<int64_t> num_keypoints) {
    const auto& scales = extractor_->options().scales;
    if (!feature::IsSingleScale(scales))
      throw std::invalid_argument(
          "extract_tensor cannot build an image pyramid (scales) from a prepared tensor: use extract(image)");
    return ExtractPrepared(PreparedFromTensor(tensor, orig_width, orig_height), num_keypoints);
  }

  py::array Describe(const py::handle& image, const py::handle& keypoints, bool bgr) {
    const at::Tensor k = NumpyToMatrix(keypoints, 2, "keypoints");
    return DescribePrepared(Prepare(image, extractor_->options().size, bgr), k);
  }

  py::array DescribeTensor(const py::handle& tensor, int orig_width, int orig_height, const py::handle& keypoints) {
    const at::Tensor k = NumpyToMatrix(keypoints, 2, "keypoints");
    return DescribePrepared(PreparedFromTensor(tensor, orig_width, orig_height), k);
  }

  py::dict Dense(const py::handle& image, bool bgr, bool detector, bool descriptor) {
    return DensePrepared(Prepare(image, extractor_->options().size, bgr), detector, descriptor);
  }

  // (features, dense maps) from one pass of each network (Extractor::ExtractWithDense).
  py::tuple ExtractDense(const py::handle& image, std::optional<int64_t> num_keypoints, bool bgr, bool detector,
                         bool descriptor) {
    const io::PreparedImage p = Prepare(image, extractor_->options().size, bgr);
    feature::KeypointOptions k = extractor_->options().keypoints;
    if (num_keypoints) k.num_keypoints = *num_keypoints;
    feature::ImageFeatures f;
    feature::DenseFeatures dense;
    {
      py::gil_scoped_release release;
      f = extractor_->ExtractWithDense(p, k, feature::DenseOptions{detector, descriptor}, &dense);
    }
    return py::make_tuple(FeaturesDict(f), DenseDict(dense));
  }

  py::dict DenseTensor(const py::handle& tensor, bool detector, bool descriptor) {
    const py::array a = py::array::ensure(tensor);
    if (!a || a.ndim() != 4)
      throw std::invalid_argument("dense_tensor: expected a (1, 3, H, W) array, got " +
                                  (a ? std::to_string(a.ndim()) + " dimensions" : std::string("no array")));
    // The original size is the tensor's: the dense maps know no other.
    return DensePrepared(PreparedFromTensor(tensor, int(a.shape(3)), int(a.shape(2))), detector, descriptor);
  }

  const feature::Extractor& extractor() const { return *extractor_; }
  const std::string& detector_path() const { return detector_path_; }
  const std::string& descriptor_path() const { return descriptor_path_; }
  const std::string& fallback_note() const { return fallback_note_; }

 private:
  py::dict ExtractPrepared(const io::PreparedImage& p, std::optional<int64_t> num_keypoints) {
    feature::KeypointOptions k = extractor_->options().keypoints;
    if (num_keypoints) k.num_keypoints = *num_keypoints;
    feature::ImageFeatures f;
    double ms = 0;
    {
      py::gil_scoped_release release;
      const auto t0 = util::Clock::now();
      f = extractor_->Extract(p, k);
      ms = util::MsSince(t0);
    }
    py::dict d = FeaturesDict(f);
    d["extract_ms"] = ms;  // the C++ call alone (networks + sampling), for the binding's overhead
    return d;
  }

  py::dict DensePrepared(const io::PreparedImage& p, bool detector, bool descriptor) {
    feature::DenseFeatures f;
    {
      py::gil_scoped_release release;
      f = extractor_->Dense(p, feature::DenseOptions{detector, descriptor});
    }
    return DenseDict(f);
  }

  static py::dict DenseDict(const feature::DenseFeatures& f) {
    py::dict d;
    auto put = [&](const char* key, const at::Tensor& t) {
      d[key] = t.defined() ? py::object(TensorToNumpy(t)) : py::object(py::none());
    };
    put("logits", f.logits);
    put("score_map", f.score_map);
    put("descriptions", f.descriptions);
    return d;
  }

  py::array DescribePrepared(const io::PreparedImage& p, const at::Tensor& keypoints) {
    at::Tensor d;
    {
      py::gil_scoped_release release;
      d = extractor_->Describe(p, keypoints);
    }
    return TensorToNumpy(d);
  }

  std::unique_ptr<feature::Extractor> extractor_;
  std::string detector_path_, descriptor_path_, fallback_note_;
};

class PyMatcher {
 public:
  PyMatcher(std::string matcher, const py::object& descriptor, const std::string& lightglue, double threshold,
            double inv_temp, bool normalize, double depth_confidence, double width_confidence,
            const std::string& lightglue_precision, const std::string& steerer, int steer_subset,
            const std::string& device, bool download) {
    const std::string desc_name = NameOrEmpty(descriptor, "descriptor");
    if (steer_subset < 0) throw std::invalid_argument("steer_subset must be >= 0 (0 = the default)");
    py::gil_scoped_release release;
    if (!desc_name.empty())
      descriptor_ = models::ResolveModel(desc_name, models::NetworkKind::kDescriptor, download).path;
    // As `dedode match`: named LightGlue weights mean LightGlue; auto follows the descriptor.
    if (matcher == "auto" && lightglue != "auto") matcher = "lightglue";
    if (matcher == "auto") matcher = descriptor_.empty() ? "dual-softmax" : models::AutoMatcherFor(descriptor_);
    feature::FeatureMatcherOptions o;
    o.type = feature::ParseMatcherType(matcher);
    o.device = util::ParseDevice(device);
    o.dual_softmax.inv_temperature = inv_temp;
    o.dual_softmax.normalize = normalize;
    o.lightglue.depth_confidence = depth_confidence;
    o.lightglue.width_confidence = width_confidence;
    o.lightglue.precision = models::ParsePrecision(lightglue_precision, "lightglue_precision");
    if (threshold != -1) {
      if (!(threshold >= 0 && threshold < 1))
        throw std::invalid_argument("threshold must be in [0, 1) or -1 (the matcher's default), got " +
                                    std::to_string(threshold));
      (o.type == feature::MatcherType::kLightGlue ? o.lightglue.filter_threshold : o.dual_softmax.threshold) =
          threshold;
    }
    o.Check();
    if (o.type == feature::MatcherType::kDualSoftmax) {
      matcher_ = std::make_shared<const feature::FeatureMatcher>(o);
    } else {
      models::PresetOptions po;
      po.download = download;
      matcher_ = std::make_shared<const feature::FeatureMatcher>(
          o, models::LoadLightGluePreset(lightglue, descriptor_.empty() ? "B" : descriptor_, po));
    }
    steerer_ = steerer == "auto" ? (descriptor_.empty() ? "" : feature::DefaultSteererSpec(descriptor_)) : steerer;
    if (steerer_ == "none") steerer_.clear();
    if (!steerer_.empty()) feature::CheckSteererSpec(steerer_);  // a bad spec here, not at the first match
    steering_.subset_size = steer_subset;
    steering_.Check();
  }

  py::dict Match(const py::handle& kpts_a, const py::handle& desc_a, int width_a, int height_a,
                 const py::handle& kpts_b, const py::handle& desc_b, int width_b, int height_b,
                 const py::handle& scales_a, const py::handle& scales_b) const {
    feature::ImageFeatures a = Features(kpts_a, desc_a, width_a, height_a, "a");
    feature::ImageFeatures b = Features(kpts_b, desc_b, width_b, height_b, "b");
    // Multi-scale features (Extractor(scales=...)'s keypoint_scales): matched level pair by
    // level pair (feature/pyramid_levels.h).
    a.keypoint_scales = LevelScales(scales_a, a, "keypoint_scales_a");
    b.keypoint_scales = LevelScales(scales_b, b, "keypoint_scales_b");
    if (a.descriptions.size(1) != b.descriptions.size(1))
      throw std::invalid_argument("descriptions have " + std::to_string(a.descriptions.size(1)) + " (a) and " +
                                  std::to_string(b.descriptions.size(1)) + " (b) dimensions");
    feature::FeatureMatch fm;
    int power = -1;
    {
      py::gil_scoped_release release;
      if (steerer_.empty()) {
        fm = matcher_->Match(a, b);
      } else {
        const feature::Steerer s = feature::MakeSteerer(steerer_, int(a.descriptions.size(1)));
        const feature::SteeredFeatureMatch sm = feature::MatchSteered(*matcher_, a, b, s, steering_);
        fm = sm.match;
        power = sm.power;
      }
    }
    py::dict d;
    d["indices"] = TensorToNumpy(fm.matches.indices.to(at::kCPU));
    d["scores"] = TensorToNumpy(fm.matches.probabilities.to(at::kCPU));
    d["layers_run"] = fm.layers_run;
    d["steer_power"] = power;
    if (!fm.levels.empty())  // float32 levels, shown as given (0.71, not 0.7099999785)
      d["levels"] =
          py::make_tuple(std::round(fm.levels[0].scale_a * 1e6) / 1e6, std::round(fm.levels[0].scale_b * 1e6) / 1e6);
    return d;
  }

  std::string Summary() const { return matcher_->Summary() + (steerer_.empty() ? "" : ", steerer " + steerer_); }
  std::string type() const { return feature::MatcherTypeName(matcher_->type()); }
  const std::string& steerer() const { return steerer_; }

 private:
  static at::Tensor LevelScales(const py::handle& scales, const feature::ImageFeatures& f, const std::string& what) {
    if (scales.is_none()) return at::Tensor();
    const at::Tensor s =
        NumpyToMatrix(py::module_::import("numpy").attr("reshape")(scales, py::make_tuple(-1, 1)), 1, what)
            .reshape({-1})
            .contiguous();
    if (s.size(0) != f.keypoints.size(0))
      throw std::invalid_argument(what + " has " + std::to_string(s.size(0)) + " entries for " +
                                  std::to_string(f.keypoints.size(0)) + " keypoints");
    return s;
  }

  static feature::ImageFeatures Features(const py::handle& kpts, const py::handle& desc, int width, int height,
                                         const std::string& side) {
    feature::ImageFeatures f;
    f.keypoints = NumpyToMatrix(kpts, 2, "keypoints_" + side);
    f.descriptions = NumpyToMatrix(desc, -1, "descriptions_" + side);
    if (f.keypoints.size(0) != f.descriptions.size(0))
      throw std::invalid_argument("keypoints_" + side + " has " + std::to_string(f.keypoints.size(0)) +
                                  " rows but descriptions_" + side + " has " + std::to_string(f.descriptions.size(0)));
    if (width <= 0 || height <= 0)
      throw std::invalid_argument("image size of " + side + " must be positive, got " + std::to_string(width) + "x" +
                                  std::to_string(height));
    f.width = width;
    f.height = height;
    f.scores = at::zeros({f.keypoints.size(0)});
    return f;
  }

  std::shared_ptr<const feature::FeatureMatcher> matcher_;
  std::string descriptor_, steerer_;
  feature::SteeringOptions steering_;  // dual-softmax: max-sim; LightGlue: the turn estimate's subset
};

models::NetworkKind ParseKind(const std::string& kind) {
  if (kind == "detector") return models::NetworkKind::kDetector;
  if (kind == "descriptor") return models::NetworkKind::kDescriptor;
  if (kind == "lightglue") return models::NetworkKind::kLightGlue;
  throw std::invalid_argument("kind must be detector, descriptor or lightglue, got '" + kind + "'");
}

}  // namespace

}  // namespace dedode::python

PYBIND11_MODULE(_core, m) {
  using namespace dedode;
  using python::PyExtractor;
  using python::PyMatcher;
  m.doc() = "dedode_cpp's compiled core (numpy in, numpy out); use the dedode_cpp package";
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const dedode::FileNotFound& e) {
      PyErr_SetString(PyExc_FileNotFoundError, e.what());
    }
  });

  py::class_<PyExtractor>(m, "Extractor", "Detector and/or descriptor on images (feature::Extractor)")
      .def(py::init<const py::object&, const py::object&, int64_t, int, int, bool, const std::string&,
                    const std::string&, bool, bool, bool, bool, const std::string&, bool, bool,
                    const std::vector<double>&>(),
           "detector"_a = "auto", "descriptor"_a = "auto", "num_keypoints"_a = 10000, "width"_a = 784, "height"_a = 784,
           "keep_aspect"_a = false, "device"_a = "cpu", "precision"_a = "fp32", "increase_coverage"_a = true,
           "remove_borders"_a = false, "use_nms"_a = false, "download"_a = false,
           "dinov2"_a = "dinov2_vitl14_pretrain.pth", "reference_engine"_a = false, "caching_allocator"_a = true,
           "scales"_a = std::vector<double>{1.0})
      .def("extract", &PyExtractor::Extract, "image"_a, "num_keypoints"_a = py::none(), "bgr"_a = false,
           "Detect (and describe) one image: a path or an H x W [x C] array. Returns a dict with keypoints "
           "(K, 2) pixels, scores (K,), descriptions (K, D) or None, width, height; with scales other than [1] also "
           "keypoint_scales (K,), the pyramid scale of each keypoint.")
      .def("extract_tensor", &PyExtractor::ExtractTensor, "tensor"_a, "orig_width"_a, "orig_height"_a,
           "num_keypoints"_a = py::none(), "The same on an ImageNet-normalised (1, 3, H, W) float array, as is.")
      .def("describe", &PyExtractor::Describe, "image"_a, "keypoints"_a, "bgr"_a = false,
           "Descriptions (K, D) of given keypoints (K, 2) in pixels of the original image.")
      .def("describe_tensor", &PyExtractor::DescribeTensor, "tensor"_a, "orig_width"_a, "orig_height"_a, "keypoints"_a)
      .def("dense", &PyExtractor::Dense, "image"_a, "bgr"_a = false, "detector"_a = true, "descriptor"_a = true,
           "The dense outputs at the inference size: a dict with logits (H, W), score_map (H, W) (softmax over "
           "all pixels) and descriptions (D, H, W), each None where the network is absent or not asked for.")
      .def("dense_tensor", &PyExtractor::DenseTensor, "tensor"_a, "detector"_a = true, "descriptor"_a = true,
           "The same on an ImageNet-normalised (1, 3, H, W) float array, as is.")
      .def("extract_dense", &PyExtractor::ExtractDense, "image"_a, "num_keypoints"_a = py::none(), "bgr"_a = false,
           "detector"_a = true, "descriptor"_a = true,
           "extract and dense from one pass of each network (single scale): a tuple (features dict, dense dict); "
           "with the grid, the descriptions are sampled from it.")
      .def_property_readonly("detector_path", &PyExtractor::detector_path)
      .def_property_readonly("descriptor_path", &PyExtractor::descriptor_path)
      .def_property_readonly("fallback_note", &PyExtractor::fallback_note,
                             "Which official files 'auto' replaced by the bundled S ('' when none)")
      .def_property_readonly("has_detector", [](const PyExtractor& e) { return e.extractor().has_detector(); })
      .def_property_readonly("has_descriptor", [](const PyExtractor& e) { return e.extractor().has_descriptor(); })
      .def_property_readonly("descriptor_dim", [](const PyExtractor& e) { return e.extractor().descriptor_dim(); })
      .def_property_readonly("num_keypoints",
                             [](const PyExtractor& e) { return e.extractor().options().keypoints.num_keypoints; })
      .def_property_readonly("size",
                             [](const PyExtractor& e) {
                               const auto& s = e.extractor().options().size;
                               return py::make_tuple(s.width, s.height);
                             })
      .def_property_readonly("device", [](const PyExtractor& e) { return util::DeviceName(e.extractor().device()); })
      .def_property_readonly("engine_summary", [](const PyExtractor& e) { return e.extractor().EngineSummary(); });

  py::class_<PyMatcher>(m, "Matcher", "Dual-softmax or LightGlue, with the descriptor's steerer (as `dedode match`)")
      .def(py::init<std::string, const py::object&, const std::string&, double, double, bool, double, double,
                    const std::string&, const std::string&, int, const std::string&, bool>(),
           "matcher"_a = "auto", "descriptor"_a = py::none(), "lightglue"_a = "auto", "threshold"_a = -1.0,
           "inv_temp"_a = 20.0, "normalize"_a = true, "depth_confidence"_a = 0.95, "width_confidence"_a = 0.99,
           "lightglue_precision"_a = "fp32", "steerer"_a = "auto", "steer_subset"_a = 0, "device"_a = "cpu",
           "download"_a = false)
      .def("match", &PyMatcher::Match, "keypoints_a"_a, "descriptions_a"_a, "width_a"_a, "height_a"_a, "keypoints_b"_a,
           "descriptions_b"_a, "width_b"_a, "height_b"_a, "keypoint_scales_a"_a = py::none(),
           "keypoint_scales_b"_a = py::none(),
           "Returns a dict: indices (M, 2) int64 into a's and b's keypoints, scores (M,), layers_run, steer_power; "
           "with keypoint_scales (multi-scale features of Extractor(scales=...)) one level of each is matched and "
           "levels = (scale_a, scale_b) says which.")
      .def_property_readonly("summary", &PyMatcher::Summary)
      .def_property_readonly("type", &PyMatcher::type)
      .def_property_readonly("steerer", &PyMatcher::steerer);

  m.def(
      "dual_softmax_match",
      [](const py::handle& desc_a, const py::handle& desc_b, double inv_temp, double threshold, bool normalize) {
        const at::Tensor a = python::NumpyToMatrix(desc_a, -1, "descriptions_a");
        const at::Tensor b = python::NumpyToMatrix(desc_b, a.size(1), "descriptions_b");
        feature::MatcherOptions o;
        o.inv_temperature = inv_temp;
        o.threshold = threshold;
        o.normalize = normalize;
        o.Check();
        feature::Matches r;
        {
          py::gil_scoped_release release;
          r = feature::DualSoftmaxMatch(a, b, o);
        }
        return py::make_tuple(python::TensorToNumpy(r.indices), python::TensorToNumpy(r.probabilities));
      },
      "descriptions_a"_a, "descriptions_b"_a, "inv_temp"_a = 20.0, "threshold"_a = 0.01, "normalize"_a = true,
      "Mutual-argmax dual-softmax matches: (indices (M, 2) int64, probabilities (M,))");
  m.def(
      "prepare_image",
      [](const py::handle& image, int width, int height, bool keep_aspect, bool bgr) {
        io::ImageSizeOptions s;
        s.width = width;
        s.height = height;
        s.keep_aspect = keep_aspect;
        s.Check();
        const io::PreparedImage p = python::Prepare(image, s, bgr);
        return py::make_tuple(python::TensorToNumpy(p.tensor), p.orig_width, p.orig_height);
      },
      "image"_a, "width"_a = 784, "height"_a = 784, "keep_aspect"_a = false, "bgr"_a = false,
      "Resize (PIL bicubic) and ImageNet-normalise: ((1, 3, H, W) float32, original width, original height)");
  m.def(
      "read_image",
      [](const std::string& path) {
        cv::Mat rgb;
        {
          py::gil_scoped_release release;
          rgb = io::ReadImageRgb(path);
        }
        return python::RgbToNumpy(rgb);
      },
      "path"_a, "Decode an image file to H x W x 3 RGB (uint8, or uint16 for 16-bit files)");
  m.def(
      "draw_matches",
      [](const py::handle& image_a, const py::handle& kpts_a, const py::handle& image_b, const py::handle& kpts_b,
         int height, int max_lines, const std::string& caption) {
        auto rgb = [](const py::handle& im) {
          if (!python::IsPath(im)) return python::EightBitOrAsIs(python::NumpyToRgb(im, false));
          const std::string path = python::PathOf(im);
          py::gil_scoped_release release;  // decoding a file touches no Python object
          return python::EightBitOrAsIs(io::ReadImageRgb(path));
        };
        const cv::Mat a = rgb(image_a), b = rgb(image_b);
        const at::Tensor ka = python::NumpyToMatrix(kpts_a, 2, "keypoints_a");
        const at::Tensor kb = python::NumpyToMatrix(kpts_b, 2, "keypoints_b");
        if (ka.size(0) != kb.size(0))
          throw std::invalid_argument("keypoints_a and keypoints_b must hold the same number of matched points");
        feature::MatchVizOptions o;
        o.height = height;
        o.max_lines = max_lines;
        o.caption = caption;
        o.Check();
        cv::Mat bgr;
        {
          py::gil_scoped_release release;
          bgr = feature::DrawMatches(a, ka, b, kb, o);
        }
        cv::Mat out;
        cv::cvtColor(bgr, out, cv::COLOR_BGR2RGB);
        return python::RgbToNumpy(out);
      },
      "image_a"_a, "keypoints_a"_a, "image_b"_a, "keypoints_b"_a, "height"_a = 600, "max_lines"_a = 300,
      "caption"_a = "", "Side-by-side drawing of matched points (M, 2) in each image: H x W x 3 uint8 RGB");
  m.def(
      "write_image",
      [](const std::string& path, const py::handle& rgb) {
        const cv::Mat image = python::NumpyToRgb(rgb, false, 1);  // a copy: the GIL is not needed after it
        py::gil_scoped_release release;
        cv::Mat bgr;
        cv::cvtColor(python::EightBitOrAsIs(image), bgr, cv::COLOR_RGB2BGR);
        feature::WriteImage(path, bgr);
      },
      "path"_a, "image"_a, "Write an RGB array (PNG / JPEG by the file's extension)");
  m.def(
      "resolve_model",
      [](const std::string& name, const std::string& kind, bool download) {
        py::gil_scoped_release release;
        return models::ResolveModel(name, python::ParseKind(kind), download).path;
      },
      "name"_a, "kind"_a, "download"_a = false,
      "The file a name, alias or path stands for (kind: detector | descriptor | lightglue)");
  m.def(
      "set_num_threads",
      [](int n) {
        if (n < 1) throw std::invalid_argument("set_num_threads: n must be >= 1, got " + std::to_string(n));
        at::set_num_threads(n);
      },
      "n"_a, "CPU threads of the networks and matchers (libtorch intra-op threads; default: all cores)");
  m.def("get_num_threads", [] { return at::get_num_threads(); });
  m.def("bundled_model_dirs", &models::BundledModelDirs, "Where the bundled model S is looked for, in order");
  m.def(
      "official_weights",
      [] {
        py::list out;
        for (const auto& w : models::OfficialWeightsList()) out.append(py::make_tuple(w.file, w.what, w.url));
        return out;
      },
      "(file, what, url) of each official weights file dedode knows");
}
