#include "dedode/train/trainer.h"

#include <algorithm>
#include <array>
#include <stdexcept>
#include <string>

#include "dedode/util/enum_names.h"

namespace dedode::train {
namespace {
constexpr util::EnumName<TrainTask> kTaskNames[] = {
    {TrainTask::kDetector, "detector"}, {TrainTask::kDescriptor, "descriptor"}, {TrainTask::kLightGlue, "lightglue"}};
}  // namespace

TrainTask ParseTrainTask(const std::string& name) { return util::ParseEnum(name, kTaskNames, "trainer: task"); }
const char* TrainTaskName(TrainTask task) { return util::NameOf(task, kTaskNames); }

TrainerOptions TrainerOptions::Detector() { return TrainerOptions(); }

TrainerOptions TrainerOptions::Descriptor() {
  TrainerOptions o;
  o.task = TrainTask::kDescriptor;
  o.preset = "B";
  o.num_pairs = 800000;  // official: 100,000 steps of 8 pairs
  o.batch_size = 8;
  o.encoder_lr = 1e-5;
  o.decoder_lr = 2e-4;
  o.eval_every = 1000;  // official: the NLL benchmark after every 1000-step chunk
  o.eval_keypoints = 5000;
  o.output_dir = "dedode_train_descriptor";
  o.data.augment.rotate = o.data.augment.flip = false;  // official use_horizontal_flip_aug = False, no rotations
  o.data.prior_detections = false;                      // the descriptor loss does not use them
  o.homography.augment.rotate = o.homography.augment.flip = false;
  o.homography.prior_detections = false;
  return o;
}

TrainerOptions TrainerOptions::LightGlue() {
  TrainerOptions o;
  o.task = TrainTask::kLightGlue;
  o.preset = "S";
  o.num_pairs = 20000;
  o.batch_size = 8;
  o.encoder_lr = 0;  // no encoder: every LightGlue parameter is in the decoder group
  o.decoder_lr = 1e-4;
  o.weight_decay = 0;
  o.grad_clip = 1e6;  // glue-factory does not clip
  o.eval_every = 250;
  o.eval_keypoints = 512;
  o.output_dir = "dedode_train_lightglue";
  o.data.augment.rotate = o.data.augment.flip = false;
  o.data.prior_detections = false;
  o.homography.augment.rotate = o.homography.augment.flip = false;
  o.homography.prior_detections = false;
  return o;
}

double TrainerOptions::HomographyFraction() const {
  if (homography_fraction >= 0) return homography_fraction;
  const bool mega = !data.data_root.empty(), homog = !homography.photos_dir.empty();
  return homog ? (mega ? 0.5 : 1.0) : 0.0;
}

models::DecoderConfig TrainerOptions::ModelConfig() const {
  if (task == TrainTask::kLightGlue)
    throw std::invalid_argument("trainer: the lightglue task has no DeDoDe decoder (see TrainerOptions::lightglue)");
  const bool det = task == TrainTask::kDetector;
  const bool compact = preset == "S" || preset == "tiny";
  if (!compact && (!arch.encoder_widths.empty() || arch.hidden_blocks >= 0 || arch.dim >= 0))
    throw std::invalid_argument("trainer: arch overrides need a compact preset (S or tiny), not '" + preset + "'");
  if (det && arch.dim >= 0) throw std::invalid_argument("trainer: arch.dim is for descriptors only");
  if (preset == "L" && det) return models::DetectorLConfig();
  if (preset == "B") return det ? models::DetectorBConfig() : models::DescriptorBConfig();
  if (!compact)
    throw std::invalid_argument("trainer: preset must be " + std::string(det ? "L, B, S or tiny" : "B, S or tiny") +
                                " for the " + TrainTaskName(task) + ", got '" + preset + "'");
  models::DecoderConfig base = det ? (preset == "S" ? models::DetectorSConfig() : models::DetectorTinyConfig())
                                   : (preset == "S" ? models::DescriptorSConfig() : models::DescriptorTinyConfig());
  if (arch.encoder_widths.empty() && arch.hidden_blocks < 0 && arch.dim < 0) return base;
  std::array<int, 4> w = base.encoder_widths;
  if (!arch.encoder_widths.empty()) {
    if (arch.encoder_widths.size() != 4)
      throw std::invalid_argument("trainer: arch.encoder_widths needs 4 values (strides 1, 2, 4, 8), got " +
                                  std::to_string(arch.encoder_widths.size()));
    std::copy(arch.encoder_widths.begin(), arch.encoder_widths.end(), w.begin());
  }
  const int blocks = arch.hidden_blocks >= 0 ? arch.hidden_blocks : base.levels.front().refiner.hidden_blocks;
  models::DecoderConfig c =
      det ? models::CompactDetectorConfig(w, blocks)
          : models::CompactDescriptorConfig(w, blocks, arch.dim >= 0 ? arch.dim : base.num_prototypes);
  c.name = base.name + "_custom";
  return c;
}

void TrainerOptions::Check() const {
  arch.Check();
  if (task != TrainTask::kLightGlue) ModelConfig();
  if (num_pairs < 1 || batch_size < 1) throw std::invalid_argument("trainer: num_pairs and batch_size must be >= 1");
  if (gradient_checkpointing && task == TrainTask::kLightGlue)
    throw std::invalid_argument(
        "trainer: gradient_checkpointing applies to the detector and descriptor networks, not to lightglue");
  if (!(encoder_lr >= 0) || !(decoder_lr >= 0) || !(weight_decay >= 0))
    throw std::invalid_argument("trainer: learning rates and weight decay must be >= 0");
  if (!(grad_clip > 0)) throw std::invalid_argument("trainer: grad_clip must be > 0");
  if (!device.is_cpu() && !device.is_cuda())
    throw std::invalid_argument("trainer: device must be cpu or cuda[:N], got '" + device.str() + "'");
  if (precision != models::Precision::kFloat32 && !device.is_cuda())
    throw std::invalid_argument(std::string("trainer: precision ") + models::PrecisionName(precision) +
                                " (autocast) needs --device cuda; CPU trains in fp32");
  if (sample_chunk_steps < 1 || log_every < 1 || eval_every < 0 || checkpoint_every < 0 || eval_pairs < 0 ||
      eval_keypoints < 1)
    throw std::invalid_argument("trainer: step counts must be >= 1 (eval_every, checkpoint_every, eval_pairs >= 0)");
  if (output_dir.empty()) throw std::invalid_argument("trainer: output_dir is empty");
  dist.Check();
  if (batch_size % dist.world_size != 0)
    throw std::invalid_argument("trainer: batch_size " + std::to_string(batch_size) +
                                " is not divisible by world_size " + std::to_string(dist.world_size));
  const bool mega = !data.data_root.empty(), homog = !homography.photos_dir.empty();
  if (!mega && !homog)
    throw std::invalid_argument(
        "trainer: no training data: set data.data_root (MegaDepth layout) and/or "
        "homography.photos_dir (a folder of photos)");
  const double f = HomographyFraction();
  if (!(homography_fraction == -1 || (homography_fraction >= 0 && homography_fraction <= 1)))
    throw std::invalid_argument("trainer: homography_fraction must be in [0, 1] or -1 (auto), got " +
                                std::to_string(homography_fraction));
  if (f > 0 && !homog) throw std::invalid_argument("trainer: homography_fraction > 0 needs homography.photos_dir");
  if (f < 1 && !mega) throw std::invalid_argument("trainer: homography_fraction < 1 needs data.data_root");
  if (mega) data.Check();
  if (homog) homography.Check();
  if (task == TrainTask::kDetector) loss.Check();
  if (task == TrainTask::kDescriptor) descriptor.Check();
  if (task == TrainTask::kLightGlue) lightglue.Check();
}

void LightGlueTrainingOptions::Check() const {
  if (detector.empty() || descriptor.empty())
    throw std::invalid_argument("trainer: the lightglue task needs lightglue.detector and lightglue.descriptor");
  if (num_keypoints < 2) throw std::invalid_argument("trainer: lightglue.num_keypoints must be >= 2");
  models::LightGlueConfig c;
  c.input_dim = 1;
  c.descriptor_dim = descriptor_dim;
  c.n_layers = n_layers;
  c.num_heads = num_heads;
  c.Check();
  homography_gt.Check();
  depth_gt.Check();
  loss.Check();
  if (!(filter_threshold >= 0 && filter_threshold < 1))
    throw std::invalid_argument("trainer: lightglue.filter_threshold must be in [0, 1)");
}

void ArchitectureOptions::Check() const {
  if (!encoder_widths.empty() && encoder_widths.size() != 4)
    throw std::invalid_argument("trainer: arch.encoder_widths needs 4 values (strides 1, 2, 4, 8), got " +
                                std::to_string(encoder_widths.size()));
  for (int w : encoder_widths)
    if (w < 1) throw std::invalid_argument("trainer: arch.encoder_widths must be >= 1");
  if (hidden_blocks < -1 || dim < -1 || dim == 0)
    throw std::invalid_argument("trainer: arch.hidden_blocks must be >= 0 and arch.dim >= 1 (or -1 = the preset's)");
}

void DescriptorTrainingOptions::Check() const {
  if (detector.empty())
    throw std::invalid_argument("trainer: the descriptor task needs descriptor.detector (a detector .pth)");
  if (num_keypoints < 1) throw std::invalid_argument("trainer: descriptor.num_keypoints must be >= 1");
  if (!(eval_pixels > 0)) throw std::invalid_argument("trainer: descriptor.eval_pixels must be > 0");
  if (steerer != "none" && steerer != "C4" && steerer != "SO2")
    throw std::invalid_argument("trainer: descriptor.steerer must be none, C4 or SO2, got '" + steerer + "'");
  steer_rotations.Check();
  if (steerer == "C4" && steer_rotations.rotations == "continuous")
    throw std::invalid_argument("trainer: a C4 steerer steers quarter turns only (steer_rotations.rotations quarter)");
  if (steerer == "none" && steer_rotations.rotations != "none")
    throw std::invalid_argument("trainer: descriptor.steer_rotations needs a steerer (descriptor.steerer C4 or SO2)");
  loss.Check();
}

}  // namespace dedode::train
