// DeDoDe training (official DeDoDe/train.py): one trainer, two tasks.
//   detector:   experiments/dedode_detector.py with the v2 recipe of
//               ../shared/papers/dedode_v2.tex: KeyPointLoss with the v2 switches,
//               MegaDepth pairs with shake + quarter turns + flip (TrainerOptions::Detector()).
//   descriptor: experiments/dedode_descriptor-B.py (DeDoDe v1): a frozen detector's top-k
//               keypoints, DescriptorLoss (train/descriptor_loss.h), AdamW encoder 1e-5 /
//               decoder 2e-4, batch 8 (TrainerOptions::Descriptor()).
// Both: AdamW with an encoder and a decoder learning rate, cosine annealing over the whole
// run, gradient-norm clipping (0.01), and two sources of pairs: MegaDepth-layout scenes
// (`data`) and homography pairs from photos (`homography`), mixed per step by
// `homography_fraction`.
//
// Reproducibility: the pairs of step s come from a weighted draw seeded by (seed, s /
// sample_chunk_steps) and each pair's shake/augmentation from (seed, s, slot), so a run
// resumed from a checkpoint (model, optimiser, step; no other state exists) reproduces the
// uninterrupted run exactly on the same machine and thread count.
//
// Data parallel: world_size processes each take batch_size / world_size consecutive
// slots of every step and average gradients (train/distributed.h). The official joint NLL
// is a sum over the batch, so each rank scales its NLL by world_size: the averaged
// gradient then equals the single-process gradient of the whole batch (exact with per-pair
// top-k, i.e. v2; BatchNorm statistics stay per rank, as in PyTorch DDP without SyncBN).
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <c10/core/Device.h>

#include "dedode/models/precision.h"
#include "dedode/models/presets.h"
#include "dedode/train/descriptor_loss.h"
#include "dedode/train/distributed.h"
#include "dedode/train/homography_dataset.h"
#include "dedode/train/keypoint_loss.h"
#include "dedode/train/lightglue_gt.h"
#include "dedode/train/lightglue_loss.h"
#include "dedode/train/megadepth_dataset.h"
#include "dedode/train/steer_augment.h"

namespace dedode::train {

// Overrides of a compact preset's architecture (models/presets.h CompactDetectorConfig).
struct ArchitectureOptions {
  std::vector<int> encoder_widths;  // VGG stage widths w0..w3 (4 values; empty = the preset's); S and tiny only
  int hidden_blocks = -1;           // depthwise blocks per decoder level (-1 = the preset's); S and tiny only
  int dim = -1;                     // descriptor: description dimension (-1 = the preset's); S and tiny only
  void Check() const;               // throws std::invalid_argument naming the bad option
};

struct DescriptorTrainingOptions {
  std::string detector;          // frozen detector .pth (path, weights-dir name, or one trained here); required
  int64_t num_keypoints = 5000;  // detector top-k per image fed to the loss (official 5000)
  DescriptorLossOptions loss;    // objective (B recipe: normalise, inv_temp 20)
  double eval_pixels = 3;        // held-out mutual-NN precision: correct within this many px (training size)
  // Rotation steerer the descriptor is trained for (train/steer_augment.h; rotation_steerers
  // setting C): none, C4 (the fixed C4 Perm generator, quarter turns) or SO2 (the fixed SO2
  // Spread Lie generator, any angle); the views are rotated as steer_rotations says.
  std::string steerer = "none";
  SteerAugmentOptions steer_rotations;  // rotations of the views (none / quarter / continuous; probability)
  void Check() const;                   // throws std::invalid_argument naming the bad option
};

// What a run trains; "detector" | "descriptor" in configs and on the command line.
enum class TrainTask { kDetector, kDescriptor, kLightGlue };
TrainTask ParseTrainTask(const std::string& name);  // throws std::invalid_argument listing the tasks
const char* TrainTaskName(TrainTask task);

// The LightGlue task (glue-factory's recipe, train/lightglue_loss.h): a LightGlue over a
// frozen detector's top-k keypoints and a frozen descriptor's descriptions.
struct LightGlueTrainingOptions {
  std::string detector;              // frozen detector: path, weights-dir name or alias (S, L, ...); required
  std::string descriptor;            // frozen descriptor: path, name or alias (S, B, ...); required
  int64_t num_keypoints = 512;       // detector top-k per image (glue-factory homography configs: 512)
  int64_t n_layers = 9;              // transformer layers
  int64_t descriptor_dim = 256;      // transformer width (input_dim is the descriptor's dimension)
  int64_t num_heads = 4;             // attention heads
  LightGlueGtOptions homography_gt;  // homography pairs: 3 / 3 px (glue-factory homography configs)
  LightGlueGtOptions depth_gt{3.0, 5.0, true};  // depth pairs: 3 / 5 px, epipolar negatives (MegaDepth configs)
  LightGlueLossOptions loss;                    // NLL balancing, layer weights, token confidence
  double filter_threshold = 0.1;                // held-out metrics: matches of filter_matches above this score
  void Check() const;                           // throws std::invalid_argument naming the bad option
};

struct TrainerOptions {
  TrainTask task = TrainTask::kDetector;  // detector (KeyPointLoss) or descriptor (DescriptorLoss)
  std::string preset = "L";               // detector: L, B, S, tiny; descriptor: B, S, tiny (S/tiny: compact, ours)
  ArchitectureOptions arch;               // compact presets' widths / depth / dimension
  std::string init_weights;               // .pth of the same task to start from ("" = fresh); path or weights-dir name
  std::string vgg19_bn_weights;           // torchvision vgg19_bn .pth (e.g. vgg19_bn-c79401a0.pth) for the encoder
  int64_t num_pairs = 10000;              // training pairs in total (v2: 10,000)
  int batch_size = 7;                     // pairs per step over all ranks (v2: 7)
  double encoder_lr = 2e-5;               // AdamW learning rate of the VGG encoder
  double decoder_lr = 1e-4;               // AdamW learning rate of the decoder
  double weight_decay = 1e-5;             // AdamW weight decay (official)
  double grad_clip = 0.01;                // max global gradient norm (official clip_grad_norm_)
  bool batchnorm_train = true;            // BatchNorm uses batch statistics (official); false freezes them
  bool gradient_checkpointing = false;    // rerun VGG stages / refiner blocks in the backward pass: same
                                          // gradients, ~2.2x less memory, ~30-50% more time
                                          // (models/grad_checkpoint.h; not lightglue)
  c10::Device device = c10::Device(c10::kCPU);                // cpu or cuda[:N] ("device" in configs: text)
  models::Precision precision = models::Precision::kFloat32;  // fp32; on CUDA also fp16 (loss scaling) / bf16 autocast
  int threads = 0;                                            // CPU threads (0 = all cores)
  int64_t sample_chunk_steps = 1000;        // steps per weighted draw without replacement (official k)
  int64_t log_every = 10;                   // metrics line (with the inlier metric) every N steps
  int64_t eval_every = 500;                 // held-out evaluation every N steps (0 = start and end only)
  int64_t eval_pairs = 100;                 // held-out pairs per evaluation
  int64_t eval_keypoints = 10000;           // detections per image in the evaluation
  int64_t checkpoint_every = 500;           // checkpoint every N steps (0 = only at the end)
  int64_t stop_after_steps = -1;            // end this run after N steps (schedule unchanged; -1 = run to the end)
  bool resume = true;                       // continue from <output_dir>/checkpoints/latest when present
  bool progress = true;                     // progress bar on stderr (rank 0)
  std::string output_dir = "dedode_train";  // checkpoints, metrics.jsonl, exported .pth
  uint64_t seed = 0;                        // model init, pair draws, augmentation
  KeyPointLossOptions loss;                 // the objective (v2 switches by default)
  MegaDepthDatasetOptions data;             // MegaDepth-layout training pairs (split "train"); empty data_root = none
  MegaDepthDatasetOptions eval_data;    // held-out pairs; empty data_root = `data` with split "test", no augmentation
  HomographyDatasetOptions homography;  // homography pairs from photos; empty photos_dir = none
  HomographyDatasetOptions eval_homography;  // held-out ones; empty photos_dir = `homography` with split "test"
  double homography_fraction = -1;           // share of steps from homography pairs; -1 = 1 with photos only, 0 with
                                             // MegaDepth only, 0.5 with both
  DescriptorTrainingOptions descriptor;      // task descriptor: the frozen detector and the loss
  LightGlueTrainingOptions lightglue;        // task lightglue: the frozen networks, the matcher's size, GT, loss
  DistributedOptions dist;                   // rank / world size / rendezvous

  // The official recipes: DeDoDe v2 detector (the defaults above) and DeDoDe v1 descriptor B;
  // LightGlue with glue-factory's homography settings adapted to CPU (Adam-like AdamW without
  // weight decay, lr 1e-4, no clipping in effect).
  static TrainerOptions Detector();
  static TrainerOptions Descriptor();
  static TrainerOptions LightGlue();
  void Check() const;
  int64_t TotalSteps() const { return (num_pairs + batch_size - 1) / batch_size; }
  // homography_fraction with -1 resolved.
  double HomographyFraction() const;
  // The architecture this run trains (preset + arch overrides).
  models::DecoderConfig ModelConfig() const;
};

struct TrainResult {
  int64_t first_step = 0;                               // step this run started at (resume)
  int64_t last_step = 0;                                // step after the last one run
  std::vector<double> losses;                           // whole-batch loss of every step run
  std::vector<std::pair<int64_t, double>> evaluations;  // (step, held-out metric): detector percent inliers,
                                                        // descriptor mutual-NN precision
  std::vector<std::pair<int64_t, double>> eval_nll;     // descriptor: (step, held-out NLL)
  int64_t empty_steps = 0;                              // descriptor: steps skipped without a ground-truth pair
  std::string exported;                                 // final .pth (when the schedule completed)
  bool stopped = false;  // a stop signal (util/interrupt.h) ended the run after step last_step - 1, with a
                         // checkpoint at last_step: the next run with the same output resumes there
};

// Runs (or resumes) training of options.task. Writes <output_dir>/metrics.jsonl (one JSON
// object per line: step metrics, evaluations), checkpoints under <output_dir>/checkpoints/
// and, at the end, <output_dir>/dedode_<task>_<preset>.pth with the official state_dict keys.
TrainResult Train(const TrainerOptions& options);
// Train() for a detector / descriptor task (throws when options.task differs).
TrainResult TrainDetector(const TrainerOptions& options);
TrainResult TrainDescriptor(const TrainerOptions& options);
TrainResult TrainLightGlue(const TrainerOptions& options);

// Reads a trainer configuration over `defaults` (JSON object whose keys are the option names
// above, with "arch", "loss", "data", "eval_data", "homography", "eval_homography",
// "descriptor" (with its own "loss"), "dist" as nested objects); unknown keys are errors.
TrainerOptions ReadTrainerConfig(const std::string& path, const TrainerOptions& defaults = TrainerOptions::Detector());
// Every option of `options` as such a JSON config (the keys ReadTrainerConfig accepts).
std::string TrainerConfigJson(const TrainerOptions& options);

}  // namespace dedode::train
