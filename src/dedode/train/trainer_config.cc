#include "dedode/train/trainer.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "dedode/util/device.h"

namespace dedode::train {
namespace {

using nlohmann::json;

// One list of config keys for reading and writing: Visit(v, o) calls v.Field(key, &member)
// for every option and v.Object(key, f) for nested objects.
template <typename V>
void VisitData(V& v, MegaDepthDatasetOptions& d) {
  v.Field("data_root", &d.data_root);
  v.Field("split", &d.split);
  v.Field("scenes", &d.scenes);
  v.Field("test_scenes", &d.test_scenes);
  v.Field("ignore_loftr_scenes", &d.ignore_loftr_scenes);
  v.Field("ignore_imc21_scenes", &d.ignore_imc21_scenes);
  v.Field("min_overlaps", &d.min_overlaps);
  v.Field("max_overlap", &d.max_overlap);
  v.Field("max_pairs_per_scene", &d.max_pairs_per_scene);
  v.Field("scene_weight_alpha", &d.scene_weight_alpha);
  v.Field("width", &d.width);
  v.Field("height", &d.height);
  v.Field("shake", &d.shake);
  v.Field("max_detections", &d.max_detections);
  v.Field("prior_detections", &d.prior_detections);
  v.Field("detections_dir", &d.detections_dir);
  v.Field("rotate", &d.augment.rotate);
  v.Field("flip", &d.augment.flip);
  v.Field("seed", &d.seed);
}

template <typename V>
void VisitHomography(V& v, HomographyDatasetOptions& d) {
  v.Field("photos_dir", &d.photos_dir);
  v.Field("split", &d.split);
  v.Field("test_every", &d.test_every);
  v.Field("width", &d.width);
  v.Field("height", &d.height);
  v.Field("cache_side", &d.cache_side);
  v.Field("crop_min", &d.crop_min);
  v.Field("crop_max", &d.crop_max);
  v.Field("max_rotation_deg", &d.max_rotation_deg);
  v.Field("view_rotation_deg", &d.view_rotation_deg);
  v.Field("min_scale", &d.min_scale);
  v.Field("max_scale", &d.max_scale);
  v.Field("max_translation", &d.max_translation);
  v.Field("max_corner_shift", &d.max_corner_shift);
  v.Field("brightness", &d.brightness);
  v.Field("contrast", &d.contrast);
  v.Field("gamma", &d.gamma);
  v.Field("blur_probability", &d.blur_probability);
  v.Field("max_blur_sigma", &d.max_blur_sigma);
  v.Field("noise_std", &d.noise_std);
  v.Field("prior_detections", &d.prior_detections);
  v.Field("max_detections", &d.max_detections);
  v.Field("repeat_px", &d.repeat_px);
  v.Field("rotate", &d.augment.rotate);
  v.Field("flip", &d.augment.flip);
}

template <typename V>
void Visit(V& v, TrainerOptions& o) {
  v.Field("task", &o.task);
  v.Field("preset", &o.preset);
  v.Object("arch", [&](V& a) {
    a.Field("encoder_widths", &o.arch.encoder_widths);
    a.Field("hidden_blocks", &o.arch.hidden_blocks);
    a.Field("dim", &o.arch.dim);
  });
  v.Field("init_weights", &o.init_weights);
  v.Field("vgg19_bn_weights", &o.vgg19_bn_weights);
  v.Field("num_pairs", &o.num_pairs);
  v.Field("batch_size", &o.batch_size);
  v.Field("encoder_lr", &o.encoder_lr);
  v.Field("decoder_lr", &o.decoder_lr);
  v.Field("weight_decay", &o.weight_decay);
  v.Field("grad_clip", &o.grad_clip);
  v.Field("batchnorm_train", &o.batchnorm_train);
  v.Field("gradient_checkpointing", &o.gradient_checkpointing);
  v.Field("device", &o.device);
  v.Field("precision", &o.precision);
  v.Field("threads", &o.threads);
  v.Field("sample_chunk_steps", &o.sample_chunk_steps);
  v.Field("log_every", &o.log_every);
  v.Field("eval_every", &o.eval_every);
  v.Field("eval_pairs", &o.eval_pairs);
  v.Field("eval_keypoints", &o.eval_keypoints);
  v.Field("checkpoint_every", &o.checkpoint_every);
  v.Field("stop_after_steps", &o.stop_after_steps);
  v.Field("resume", &o.resume);
  v.Field("progress", &o.progress);
  v.Field("output_dir", &o.output_dir);
  v.Field("seed", &o.seed);
  v.Field("homography_fraction", &o.homography_fraction);
  if (o.task == TrainTask::kDetector) {
    v.Object("loss", [&](V& l) {
      l.Field("smoothing_size", &o.loss.smoothing_size);
      l.Field("num_matches", &o.loss.num_matches);
      l.Field("nms_size", &o.loss.nms_size);
      l.Field("topk_per_pair", &o.loss.topk_per_pair);
      l.Field("matchability_weight", &o.loss.matchability_weight);
      l.Field("detection_weight", &o.loss.detection_weight);
      l.Field("relative_depth_error_threshold", &o.loss.relative_depth_error_threshold);
      l.Field("inlier_samples", &o.loss.inlier_samples);
      l.Field("inlier_threshold", &o.loss.inlier_threshold);
    });
  } else if (o.task == TrainTask::kLightGlue) {
    v.Object("lightglue", [&](V& g) {
      g.Field("detector", &o.lightglue.detector);
      g.Field("descriptor", &o.lightglue.descriptor);
      g.Field("num_keypoints", &o.lightglue.num_keypoints);
      g.Field("n_layers", &o.lightglue.n_layers);
      g.Field("descriptor_dim", &o.lightglue.descriptor_dim);
      g.Field("num_heads", &o.lightglue.num_heads);
      g.Field("filter_threshold", &o.lightglue.filter_threshold);
      for (const auto& entry :
           {std::pair<const char*, LightGlueGtOptions*>{"homography_gt", &o.lightglue.homography_gt},
            {"depth_gt", &o.lightglue.depth_gt}}) {
        LightGlueGtOptions* gt = entry.second;  // a plain variable: C++17 lambdas cannot capture structured bindings
        g.Object(entry.first, [&](V& t) {
          t.Field("positive_px", &gt->positive_px);
          t.Field("negative_px", &gt->negative_px);
          t.Field("epipolar", &gt->epipolar);
        });
      }
      g.Object("loss", [&](V& l) {
        l.Field("nll_balancing", &o.lightglue.loss.nll_balancing);
        l.Field("gamma", &o.lightglue.loss.gamma);
        l.Field("confidence", &o.lightglue.loss.confidence);
      });
    });
  } else {
    v.Object("descriptor", [&](V& d) {
      d.Field("detector", &o.descriptor.detector);
      d.Field("num_keypoints", &o.descriptor.num_keypoints);
      d.Field("eval_pixels", &o.descriptor.eval_pixels);
      d.Field("steerer", &o.descriptor.steerer);
      d.Object("steer_rotations", [&](V& r) {
        r.Field("rotations", &o.descriptor.steer_rotations.rotations);
        r.Field("probability", &o.descriptor.steer_rotations.probability);
      });
      d.Object("loss", [&](V& l) {
        l.Field("normalize", &o.descriptor.loss.normalize);
        l.Field("inv_temp", &o.descriptor.loss.inv_temp);
        l.Field("max_distance", &o.descriptor.loss.max_distance);
        l.Field("require_valid_warp", &o.descriptor.loss.require_valid_warp);
        l.Field("relative_depth_error_threshold", &o.descriptor.loss.relative_depth_error_threshold);
      });
    });
  }
  v.Object("data", [&](V& d) { VisitData(d, o.data); });
  v.Object("eval_data", [&](V& d) { VisitData(d, o.eval_data); });
  v.Object("homography", [&](V& d) { VisitHomography(d, o.homography); });
  v.Object("eval_homography", [&](V& d) { VisitHomography(d, o.eval_homography); });
  v.Object("dist", [&](V& d) {
    d.Field("rank", &o.dist.rank);
    d.Field("world_size", &o.dist.world_size);
    d.Field("master_addr", &o.dist.master_addr);
    d.Field("master_port", &o.dist.master_port);
    d.Field("backend", &o.dist.backend);
    d.Field("timeout_s", &o.dist.timeout_s);
  });
}

// Reads the keys present in a JSON object; any other key is an error naming its path.
class JsonReader {
 public:
  JsonReader(const json& j, std::string where) : j_(j), where_(std::move(where)) {}
  template <typename T>
  void Field(const char* key, T* v) {
    if (!j_.contains(key)) return;
    seen_.push_back(key);
    const json& x = j_.at(key);
    if constexpr (std::is_arithmetic_v<T> && !std::is_same_v<T, bool>) {
      *v = Number<T>(x, key);
    } else if constexpr (IsNumberVector<T>::value) {
      if (!x.is_array())
        throw std::invalid_argument(where_ + ": bad value for '" + key + "': expected an array, got " + x.dump());
      T out;
      for (const json& e : x) out.push_back(Number<typename T::value_type>(e, key));
      *v = std::move(out);
    } else {
      try {
        *v = x.get<T>();
      } catch (const json::exception& e) {
        throw std::invalid_argument(where_ + ": bad value for '" + key + "': " + e.what());
      }
    }
  }
  template <typename T>
  struct IsNumberVector : std::false_type {};
  template <typename U>
  struct IsNumberVector<std::vector<U>>
      : std::bool_constant<std::is_arithmetic_v<U> && !std::is_same_v<U, bool>> {};
  // A JSON number as T, range-checked before the conversion (a value outside T's range
  // would be undefined behaviour in the conversion, not an error).
  template <typename T>
  T Number(const json& x, const char* key) const {
    const auto refuse = [&] {
      throw std::invalid_argument(
          where_ + ": bad value for '" + key + "': " + x.dump() + " is not " +
          (std::is_integral_v<T> ? "an integer in [" + std::to_string(std::numeric_limits<T>::lowest()) + ", " +
                                       std::to_string(std::numeric_limits<T>::max()) + "]"
                                 : std::string("a finite number of this field's type")));
    };
    if (!x.is_number()) {
      throw std::invalid_argument(where_ + ": bad value for '" + key + "': expected a number, got " + x.dump());
    }
    if constexpr (std::is_integral_v<T>) {
      // Exact comparisons in 64-bit integers (a double bound rounds 2^63 - 1 up).
      if (x.is_number_unsigned()) {
        if (x.get<uint64_t>() > uint64_t(std::numeric_limits<T>::max())) refuse();
        return T(x.get<uint64_t>());
      }
      if (x.is_number_integer()) {
        const int64_t i = x.get<int64_t>();
        if (i < int64_t(std::numeric_limits<T>::lowest()) ||
            (i > 0 && uint64_t(i) > uint64_t(std::numeric_limits<T>::max())))
          refuse();
        return T(i);
      }
      const double d = x.get<double>();  // 2.0e3: an integer written as a float, within 2^53
      if (!(std::abs(d) <= 9007199254740992.0) || d != std::floor(d)) refuse();
      if (d < double(std::numeric_limits<T>::lowest()) || d > double(std::numeric_limits<T>::max())) refuse();
      return T(d);
    } else {
      const double d = x.get<double>();
      if (!(d >= double(std::numeric_limits<T>::lowest()) && d <= double(std::numeric_limits<T>::max()))) refuse();
      return T(d);
    }
  }
  // Typed fields are read from their text form with the library's parsers.
  void Field(const char* key, c10::Device* v) { ParsedField(key, v, util::ParseDevice); }
  void Field(const char* key, models::Precision* v) {
    ParsedField(key, v, [](const std::string& t) { return models::ParsePrecision(t); });
  }
  void Field(const char* key, TrainTask* v) { ParsedField(key, v, ParseTrainTask); }
  template <typename F>
  void Object(const char* key, F&& f) {
    if (!j_.contains(key)) return;
    seen_.push_back(key);
    if (!j_.at(key).is_object()) throw std::invalid_argument(where_ + ": '" + key + "' must be a JSON object");
    JsonReader sub(j_.at(key), where_ + ": " + key);
    f(sub);
    sub.Finish();
  }
  template <typename T, typename Parse>
  void ParsedField(const char* key, T* v, Parse parse) {
    std::string text;
    Field(key, &text);
    if (!j_.contains(key)) return;
    try {
      *v = parse(text);
    } catch (const std::exception& e) {
      throw std::invalid_argument(where_ + ": bad value for '" + key + "': " + e.what());
    }
  }
  void Finish() const {
    for (auto it = j_.begin(); it != j_.end(); ++it)
      if (std::find(seen_.begin(), seen_.end(), it.key()) == seen_.end())
        throw std::invalid_argument(where_ + ": unknown option '" + it.key() + "'");
  }

 private:
  const json& j_;
  std::string where_;
  std::vector<std::string> seen_;
};

class JsonWriter {
 public:
  explicit JsonWriter(json* j) : j_(j) {}
  template <typename T>
  void Field(const char* key, T* v) {
    (*j_)[key] = *v;
  }
  void Field(const char* key, c10::Device* v) { (*j_)[key] = util::DeviceName(*v); }
  void Field(const char* key, models::Precision* v) { (*j_)[key] = models::PrecisionName(*v); }
  void Field(const char* key, TrainTask* v) { (*j_)[key] = TrainTaskName(*v); }
  template <typename F>
  void Object(const char* key, F&& f) {
    json sub = json::object();
    JsonWriter w(&sub);
    f(w);
    (*j_)[key] = sub;
  }

 private:
  json* j_;
};

constexpr uintmax_t kMaxConfigBytes = uintmax_t(1) << 20;

}  // namespace

TrainerOptions ReadTrainerConfig(const std::string& path, const TrainerOptions& defaults) {
  std::ifstream f(path);
  if (!f) throw std::runtime_error(path + ": cannot open the training config");
  // A config is a few KB; the bound keeps the parsed document (tens of bytes per input byte)
  // small whatever the file holds.
  std::error_code ec;
  const auto bytes = std::filesystem::file_size(path, ec);
  if (!ec && bytes > kMaxConfigBytes)
    throw std::runtime_error(path + ": " + std::to_string(bytes) + " bytes is not a training config (at most " +
                             std::to_string(kMaxConfigBytes) + ")");
  json j;
  try {
    j = json::parse(f);
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": not valid JSON: " + e.what());
  }
  if (!j.is_object()) throw std::runtime_error(path + ": the config must be a JSON object");
  if (j.contains("task") && j.at("task") != TrainTaskName(defaults.task))
    throw std::invalid_argument(path + ": \"task\" is " + j.at("task").dump() + " but this command trains the " +
                                TrainTaskName(defaults.task));
  TrainerOptions o = defaults;
  JsonReader r(j, path);
  Visit(r, o);
  r.Finish();
  return o;
}

std::string TrainerConfigJson(const TrainerOptions& options) {
  TrainerOptions o = options;
  json j = json::object();
  JsonWriter w(&j);
  Visit(w, o);
  return j.dump(2);
}

}  // namespace dedode::train
