#include "dedode/train/trainer.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <numeric>
#include <set>
#include <thread>

#include "dedode/io/checkpoint.h"
#include "dedode/models/descriptor.h"
#include "dedode/models/detector.h"
#include "dedode/models/state_dict.h"
#include "dedode/synth/scene_generator.h"
#include "dedode/train/megadepth_dataset.h"
#include "dedode/util/allocator.h"
#include "dedode/util/test_util.h"

namespace dedode::train {
namespace {
namespace fs = std::filesystem;

// Four small synthetic scenes (three for training, one held out), made once.
const std::string& DataRoot() {
  static const std::string root = [] {
    const std::string r = test::TempDir();
    for (int s = 0; s < 4; ++s) {
      synth::SceneGeneratorOptions o;
      o.textures_dir = test::Shared("datasets/photos/train");
      o.scene_name = s < 3 ? "synth000" + std::to_string(s) : "synth0100";
      o.num_images = 6;
      o.width = 192;
      o.height = 144;
      o.supersample = 1;
      o.seed = uint64_t(11 + s);
      o.sparse_points_per_image = 300;
      synth::GenerateScene(r, o);
    }
    return r;
  }();
  return root;
}

TrainerOptions TinyOptions(const std::string& out, int size) {
  TrainerOptions o;
  o.preset = "tiny";
  o.output_dir = out;
  o.batch_size = 2;
  o.encoder_lr = 1e-3;
  o.decoder_lr = 1e-3;
  o.progress = false;
  o.log_every = 1;
  o.eval_every = 0;
  o.eval_pairs = 0;
  o.checkpoint_every = 0;
  o.loss.num_matches = 128;
  o.loss.inlier_samples = 1024;
  o.data.data_root = DataRoot();
  o.data.test_scenes = {"synth0100"};
  o.data.width = o.data.height = size;
  o.data.shake = size / 16;
  o.data.max_detections = 300;
  o.eval_keypoints = 512;
  return o;
}

TEST(MegaDepthDatasetShared, SamplesPairsWithConsistentGeometry) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train");
  MegaDepthDatasetOptions o;
  o.data_root = DataRoot();
  o.test_scenes = {"synth0100"};
  o.width = o.height = 128;
  const MegaDepthDataset d(o);
  EXPECT_EQ(d.scene_names().size(), 3u);
  ASSERT_GT(d.size(), 10);
  const std::vector<int64_t> a = d.SampleItems(8, 1), b = d.SampleItems(8, 1), c = d.SampleItems(8, 2);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  EXPECT_EQ(std::set<int64_t>(a.begin(), a.end()).size(), a.size());  // without replacement
  const PairBatch p = d.Get(a[0], 7), q = d.Get(a[0], 7);
  p.Check("test");
  EXPECT_TRUE(at::equal(p.im_A, q.im_A));
  EXPECT_EQ(p.im_A.sizes(), at::IntArrayRef({1, 3, 128, 128}));
  EXPECT_EQ(p.depth_A.sizes(), at::IntArrayRef({1, 128, 128}));
  // Prior detections are present and mostly inside the image.
  const at::Tensor dx = p.detections_A[0];
  const int64_t legit =
      ((dx.select(1, 0) > 0) & (dx.select(1, 1) > 0) & (dx.select(1, 0) < 128) & (dx.select(1, 1) < 128))
          .sum()
          .item<int64_t>();
  EXPECT_GT(legit, 20);
  // Missing detections are a clear error; asking for none works.
  MegaDepthDatasetOptions bad = o;
  bad.detections_dir = DataRoot() + "/nowhere";
  EXPECT_THROW({ MegaDepthDataset x(bad); }, std::runtime_error);
  bad.prior_detections = false;
  EXPECT_NO_THROW({ MegaDepthDataset x(bad); });
  MegaDepthDatasetOptions rect = o;
  rect.width = 160;
  EXPECT_THROW({ MegaDepthDataset x(rect); }, std::invalid_argument);  // rotations need square
}

// Training reduces the loss and raises the held-out inlier metric (tiny preset, CPU).
constexpr int kLearnSteps = 200, kWindow = 20;
TEST(TrainerShared, TinyDetectorLearnsOnSyntheticScenes) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train");
#if defined(__SANITIZE_ADDRESS__)
  // A learning curve, not a memory check (283 s of the sanitizer suite at 60 steps): the
  // training loop runs under the sanitizers in the resume, Gloo and CLI training tests.
  GTEST_SKIP() << "learning test skipped under ASan (the loop is covered by the resume test)";
#endif
  util::InstallCachingAllocator();  // as the CLI does (page faults otherwise dominate)
  TrainerOptions o = TinyOptions(test::TempDir(), 128);
  o.num_pairs = 2 * kLearnSteps;
  o.eval_pairs = 24;
  o.log_every = 20;
  const TrainResult r = TrainDetector(o);
  ASSERT_EQ(int64_t(r.losses.size()), o.TotalSteps());
  ASSERT_GE(r.evaluations.size(), 2u);
  auto mean = [](const std::vector<double>& v, size_t a, size_t b) {
    return std::accumulate(v.begin() + long(a), v.begin() + long(b), 0.0) / double(b - a);
  };
  const size_t n = r.losses.size();
  const double first = mean(r.losses, 0, kWindow), last = mean(r.losses, n - kWindow, n);
  const double e0 = r.evaluations.front().second, e1 = r.evaluations.back().second;
  std::cout << "[train] tiny detector " << n << " steps: loss " << first << " -> " << last
            << ", held-out percent inliers " << e0 << " -> " << e1 << "\n";
  EXPECT_LT(last, first - 0.5);
  EXPECT_GT(e1, e0 + 0.1);  // measured 0.012 -> 0.27 with the CLI (docs/TRAINING.md)
  EXPECT_GT(e1, 3 * e0);
  ASSERT_FALSE(r.exported.empty());
  // The export is an official-key state_dict that loads strictly into a detector...
  const io::StateDict sd = io::LoadStateDict(r.exported);
  EXPECT_TRUE(sd.Contains("encoder.layers.0.weight"));
  EXPECT_TRUE(sd.Contains("decoder.layers.1.out_conv.weight"));
  // ... and that Python's torch.load reads (Debian python3-torch).
  DEDODE_REQUIRE_PYTHON("torch");
  std::string out;
  ASSERT_EQ(test::RunCommand("/usr/bin/python3 -c \"import torch; sd = torch.load('" + r.exported +
                                 "'); print(len(sd), tuple(sd['encoder.layers.0.weight'].shape), "
                                 "float(sd['decoder.layers.1.out_conv.weight'].abs().sum()) > 0)\"",
                             &out),
            0)
      << out;
  EXPECT_NE(out.find(std::to_string(sd.size()) + " (8, 3, 3, 3) True"), std::string::npos) << out;
}

// A run stopped after a checkpoint and resumed gives exactly the uninterrupted loss curve.
TEST(TrainerShared, ResumeReproducesTheUninterruptedRun) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train");
  TrainerOptions a = TinyOptions(test::TempDir(), 64);
  a.num_pairs = 2 * 8;
  const TrainResult full = TrainDetector(a);
  ASSERT_EQ(full.losses.size(), 8u);
  TrainerOptions b = a;
  b.output_dir = test::TempDir();
  b.stop_after_steps = 3;
  const TrainResult part1 = TrainDetector(b);
  ASSERT_EQ(part1.losses.size(), 3u);
  ASSERT_TRUE(fs::exists(fs::path(b.output_dir) / "checkpoints" / "latest"));
  b.stop_after_steps = -1;
  const TrainResult part2 = TrainDetector(b);
  EXPECT_EQ(part2.first_step, 3);
  ASSERT_EQ(part2.losses.size(), 5u);
  for (size_t k = 0; k < 8; ++k) {
    const double resumed = k < 3 ? part1.losses[k] : part2.losses[k - 3];
    EXPECT_EQ(resumed, full.losses[k]) << "step " << k;
  }
  // Same final weights.
  const io::StateDict wa = io::LoadStateDict(full.exported), wb = io::LoadStateDict(part2.exported);
  ASSERT_EQ(wa.size(), wb.size());
  for (size_t k = 0; k < wa.size(); ++k)
    EXPECT_TRUE(at::equal(wa.entries[k].second, wb.entries[k].second)) << wa.entries[k].first;
  // Resuming with a different schedule is refused.
  TrainerOptions c = b;
  c.num_pairs = 2 * 9;
  EXPECT_THROW(TrainDetector(c), std::runtime_error);
}

// gradient_checkpointing changes memory, not the run: the same losses and final weights.
TEST(TrainerShared, GradientCheckpointingGivesTheSameRun) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train");
  TrainerOptions a = TinyOptions(test::TempDir(), 64);
  a.num_pairs = 2 * 3;
  TrainerOptions b = a;
  b.output_dir = test::TempDir();
  b.gradient_checkpointing = true;
  const TrainResult plain = TrainDetector(a);
  testing::internal::CaptureStderr();
  const TrainResult checkpointed = TrainDetector(b);
  const std::string log = testing::internal::GetCapturedStderr();
  EXPECT_NE(log.find("gradient checkpointing on: 5 encoders / refiners"), std::string::npos) << log;
  ASSERT_EQ(plain.losses.size(), 3u);
  EXPECT_EQ(checkpointed.losses, plain.losses);
  const io::StateDict wa = io::LoadStateDict(plain.exported), wb = io::LoadStateDict(checkpointed.exported);
  ASSERT_EQ(wa.size(), wb.size());
  for (size_t k = 0; k < wa.size(); ++k)
    EXPECT_TRUE(at::equal(wa.entries[k].second, wb.entries[k].second)) << wa.entries[k].first;
  TrainerOptions lg = TrainerOptions::LightGlue();
  lg.gradient_checkpointing = true;
  test::ExpectError<std::invalid_argument>([&] { lg.Check(); }, {"gradient_checkpointing", "lightglue"});
}

// The tiny detector's training options for data-parallel runs (no BatchNorm batch
// statistics, which would differ per rank without SyncBN; no clipping: the official clip
// (norm 0.01) leaves per-element gradients of ~1e-8, the size of Adam's eps, where the
// different float summation order of 1 x N pairs and N x 1 pair is amplified: 3e-5 weight
// difference after 4 steps, vs 2.5e-6 unclipped).
TrainerOptions DdpOptions(int batch_size) {
  TrainerOptions o = TinyOptions(test::TempDir(), 64);
  o.batch_size = batch_size;
  o.num_pairs = batch_size * 4;
  o.batchnorm_train = false;
  o.grad_clip = 1e6;
  return o;
}

// The same options as a config file for the CLI.
std::string WriteDdpConfig(const TrainerOptions& o, const std::string& dir) {
  nlohmann::json cfg = {{"preset", "tiny"},
                        {"batch_size", o.batch_size},
                        {"num_pairs", o.num_pairs},
                        {"encoder_lr", o.encoder_lr},
                        {"decoder_lr", o.decoder_lr},
                        {"progress", false},
                        {"log_every", 1},
                        {"eval_every", 0},
                        {"eval_pairs", 0},
                        {"checkpoint_every", 0},
                        {"batchnorm_train", false},
                        {"grad_clip", o.grad_clip},
                        {"loss", {{"num_matches", 128}, {"inlier_samples", 1024}}},
                        {"data",
                         {{"data_root", DataRoot()},
                          {"test_scenes", {"synth0100"}},
                          {"width", 64},
                          {"height", 64},
                          {"shake", 4},
                          {"max_detections", 300}}}};
  std::ofstream(dir + "/train.json") << cfg.dump(2);
  return dir + "/train.json";
}

// Largest weight difference between a single-process run and a data-parallel one, after
// checking that training moved the weights at all.
void ExpectSameWeights(const TrainerOptions& o, const std::string& single, const std::string& parallel,
                       const char* what) {
  const io::StateDict a = io::LoadStateDict(single);
  const io::StateDict b = io::LoadStateDict(parallel);
  ASSERT_EQ(a.size(), b.size());
  torch::manual_seed(o.seed);  // the trainer's initial weights (same seed)
  models::DeDoDeDetector fresh(models::DetectorTinyConfig());
  const io::StateDict init = models::ModuleStateDict(*fresh);
  double worst = 0, moved = 0;
  for (size_t k = 0; k < a.size(); ++k) {
    ASSERT_EQ(a.entries[k].first, b.entries[k].first);
    if (!at::isFloatingType(a.entries[k].second.scalar_type())) continue;
    worst = std::max(worst, test::MaxAbsDiff(a.entries[k].second, b.entries[k].second));
    moved = std::max(moved, test::MaxAbsDiff(a.entries[k].second, init.entries[k].second));
  }
  std::cout << "[ddp] " << what << " vs combined batch: max abs weight difference " << worst
            << " (training moved weights by up to " << moved << ")\n";
  EXPECT_GT(moved, 1e-3);
  EXPECT_LE(worst, 1e-5);
}

// Two Gloo processes (loopback) with one pair each end with the weights of one process
// with both pairs per step.
TEST(TrainerShared, TwoProcessGlooEqualsCombinedBatch) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train");
  const TrainerOptions o = DdpOptions(2);
  const TrainResult single = TrainDetector(o);
  const std::string dir = test::TempDir();
  const int port = 20000 + int(getpid() % 20000);
  const std::string cmd = test::CliPath() + " train detector --config " + WriteDdpConfig(o, dir) + " --output " + dir +
                          "/ddp --threads 1 --world-size 2 --master-port " + std::to_string(port);
  std::string out;
  ASSERT_EQ(test::RunCommand("(" + cmd + " --rank 1 > " + dir + "/rank1.log 2>&1 &) ; " + cmd + " --rank 0", &out), 0)
      << out;
  std::cout << out;
  ExpectSameWeights(o, single.exported, dir + "/ddp/dedode_detector_tiny.pth", "2 x Gloo");
}

// Two "nodes" x two ranks started as launchers start them, with no rank flags: node 1's
// ranks get torchrun's variables (RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT),
// node 2's those of an srun step (SLURM_PROCID, SLURM_STEP_NUM_TASKS, SLURM_LOCALID, the
// rendezvous host from SLURM_STEP_NODELIST and the port from SLURM_JOB_ID). Four processes
// with one pair each end with the weights of one process with four pairs per step.
TEST(TrainerShared, LauncherEnvironmentsStartTheDataParallelJob) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train");
  const TrainerOptions o = DdpOptions(4);
  const TrainResult single = TrainDetector(o);
  const std::string dir = test::TempDir();
  const int port = 20000 + int((getpid() + 7919) % 20000);
  const std::string cmd =
      test::CliPath() + " train detector --config " + WriteDdpConfig(o, dir) + " --output " + dir + "/ddp --threads 1";
  const std::string clean = "env -u RANK -u WORLD_SIZE -u LOCAL_RANK -u MASTER_ADDR -u MASTER_PORT -u SLURM_STEP_ID ";
  auto torchrun = [&](int rank, int local) {
    return clean + "RANK=" + std::to_string(rank) + " WORLD_SIZE=4 LOCAL_RANK=" + std::to_string(local) +
           " MASTER_ADDR=127.0.0.1 MASTER_PORT=" + std::to_string(port) + " " + cmd;
  };
  auto srun = [&](int rank, int local) {
    return clean + "SLURM_STEP_ID=0 SLURM_PROCID=" + std::to_string(rank) +
           " SLURM_NTASKS=4 SLURM_STEP_NUM_TASKS=4 SLURM_LOCALID=" + std::to_string(local) +
           " SLURM_STEP_NODELIST='127.0.0.[1-2]' SLURM_JOB_ID=" + std::to_string(port - 20000) + " " + cmd;
  };
  std::string out;
  const std::string job = "(" + torchrun(1, 1) + " > " + dir + "/r1.log 2>&1 &) ; (" + srun(2, 0) + " > " + dir +
                          "/r2.log 2>&1 &) ; (" + srun(3, 1) + " > " + dir + "/r3.log 2>&1 &) ; " + torchrun(0, 0);
  ASSERT_EQ(test::RunCommand(job, &out), 0) << out;
  std::cout << out;
  EXPECT_NE(out.find("rank 0 of 4 (local rank 0) from the torchrun environment, rendezvous 127.0.0.1:" +
                     std::to_string(port)),
            std::string::npos)
      << out;
  ExpectSameWeights(o, single.exported, dir + "/ddp/dedode_detector_tiny.pth", "2 nodes x 2 ranks from launchers");
  const std::string r2 = test::ReadBytes(dir + "/r2.log");
  EXPECT_NE(
      r2.find("rank 2 of 4 (local rank 0) from the slurm environment, rendezvous 127.0.0.1:" + std::to_string(port)),
      std::string::npos)
      << r2;
  // Half of torchrun's variables: one clear error, before any rendezvous.
  EXPECT_NE(test::RunCommand(clean + "RANK=0 " + cmd, &out), 0);
  EXPECT_NE(out.find("WORLD_SIZE is missing"), std::string::npos) << out;
}

// SIGTERM mid-training: the step in flight finishes, a checkpoint at the next step is
// saved, exit 143; the rerun resumes there and completes the schedule.
TEST(TrainerShared, SigtermSavesACheckpointAndTheRerunResumes) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train");
  TrainerOptions o = DdpOptions(2);
  o.num_pairs = 2 * 60;
  const std::string dir = test::TempDir();
  const std::string cmd =
      test::CliPath() + " train detector --config " + WriteDdpConfig(o, dir) + " --output " + dir + "/run --threads 1";
  const pid_t pid = test::SpawnShell(cmd, dir + "/first.log");
  ASSERT_GE(pid, 0);
  // Signal once a few steps are logged (metrics.jsonl: one line per step).
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  int status = 0;
  bool exited = false;
  while (std::chrono::steady_clock::now() < deadline) {
    if (waitpid(pid, &status, WNOHANG) == pid) {
      exited = true;
      break;
    }
    std::ifstream metrics(dir + "/run/metrics.jsonl");
    int lines = 0;
    for (std::string l; std::getline(metrics, l);) lines += l.find("\"loss\"") != std::string::npos;
    if (lines >= 3) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_FALSE(exited) << "finished before the signal: " << test::ReadBytes(dir + "/first.log");
  kill(pid, SIGTERM);
  waitpid(pid, &status, 0);
  const std::string first = test::ReadBytes(dir + "/first.log");
  ASSERT_TRUE(WIFEXITED(status)) << first;
  ASSERT_EQ(WEXITSTATUS(status), 143) << first;
  const size_t at = first.find("resume from step ");
  ASSERT_NE(at, std::string::npos) << first;
  const int resume_step = std::stoi(first.substr(at + 17));
  EXPECT_GE(resume_step, 3);
  EXPECT_LT(resume_step, 60);
  EXPECT_TRUE(fs::exists(dir + "/run/checkpoints/latest"));
  EXPECT_FALSE(fs::exists(dir + "/run/dedode_detector_tiny.pth"));  // not exported: the schedule is not done
  std::string out;
  ASSERT_EQ(test::RunCommand(cmd, &out), 0) << out;
  EXPECT_NE(out.find("trained steps " + std::to_string(resume_step) + " .. 60"), std::string::npos) << out;
  EXPECT_TRUE(fs::exists(dir + "/run/dedode_detector_tiny.pth"));
}

// ---------------------------------------------------------------------------------------
// Descriptor training (DeDoDe v1 recipe) on homography pairs.

// A frozen tiny detector with random weights (deterministic, roughly covariant keypoints).
const std::string& TinyDetectorFile() {
  static const std::string path = [] {
    torch::manual_seed(5);
    models::DeDoDeDetector det(models::DetectorTinyConfig());
    const std::string p = test::TempDir() + "/detector_tiny.pth";
    io::SaveStateDict(models::ModuleStateDict(*det), p);
    return p;
  }();
  return path;
}

TrainerOptions TinyDescriptorOptions(const std::string& out, int size) {
  TrainerOptions o = TrainerOptions::Descriptor();
  o.preset = "tiny";
  o.output_dir = out;
  o.batch_size = 2;
  o.encoder_lr = 1e-3;
  o.decoder_lr = 1e-3;
  o.progress = false;
  o.log_every = 1;
  o.eval_every = 0;
  o.eval_pairs = 0;
  o.checkpoint_every = 0;
  o.descriptor.detector = TinyDetectorFile();
  o.descriptor.num_keypoints = 2048;
  o.eval_keypoints = 2048;
  o.homography.photos_dir = test::Shared("datasets/photos/train/skimage");
  o.homography.width = o.homography.height = size;
  o.homography.cache_side = 2 * size;
  o.homography.test_every = 4;
  return o;
}

constexpr int kDescSteps = 150;
TEST(TrainerShared, TinyDescriptorLearnsOnHomographyPairs) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train/skimage");
#if defined(__SANITIZE_ADDRESS__)
  // A learning curve, not a memory check: the descriptor training loop runs under the
  // sanitizers in DescriptorResumeReproducesTheUninterruptedRun and the config tests.
  GTEST_SKIP() << "learning test skipped under ASan (too slow; the loop is covered by the resume test)";
#endif
  util::InstallCachingAllocator();
  TrainerOptions o = TinyDescriptorOptions(test::TempDir(), 128);
  o.num_pairs = 2 * kDescSteps;
  o.eval_pairs = 12;
  o.eval_every = kDescSteps / 3;
  const TrainResult r = TrainDescriptor(o);
  ASSERT_EQ(int64_t(r.losses.size()), o.TotalSteps());
  ASSERT_GE(r.evaluations.size(), 2u);
  const double p0 = r.evaluations.front().second, p1 = r.evaluations.back().second;
  const double n0 = r.eval_nll.front().second, n1 = r.eval_nll.back().second;
  std::cout << "[train] tiny descriptor " << r.losses.size() << " steps: held-out mutual-NN precision at 3 px";
  for (const auto& [step, v] : r.evaluations) std::cout << " " << step << ":" << v;
  std::cout << "; held-out NLL " << n0 << " -> " << n1 << "; empty steps " << r.empty_steps << "\n";
  // The random-weight tiny detector's keypoints repeat poorly, which bounds the precision
  // any descriptor can reach here, and 12 held-out pairs make it noisy: measured
  // 0.0096 -> 0.033 (NLL 15.2 -> 11.7) in 150 steps with the current pair sampler (crop,
  // warp and view rotations redrawn together), 0.009 -> 0.052 (NLL 15.2 -> 12.1) with the
  // earlier one. The held-out NLL is the steadier signal; an untrained descriptor stays at
  // its starting precision and NLL.
  EXPECT_GT(p1, 2.5 * p0);
  EXPECT_GT(p1, p0 + 0.015);
  EXPECT_LT(n1, n0 - 2.5);
  // The export loads as a descriptor (architecture from the file) and Python reads it.
  ASSERT_FALSE(r.exported.empty());
  const models::DeDoDeDescriptor d = models::LoadDescriptor(r.exported);
  EXPECT_EQ(d->dim(), 32);
  DEDODE_REQUIRE_PYTHON("torch");
  std::string out;
  ASSERT_EQ(test::RunCommand("/usr/bin/python3 -c \"import torch; sd = torch.load('" + r.exported +
                                 "'); print(tuple(sd['decoder.layers.1.out_conv.weight'].shape))\"",
                             &out),
            0)
      << out;
  EXPECT_NE(out.find("(33, 16, 1, 1)"), std::string::npos) << out;
}

TEST(TrainerShared, DescriptorResumeReproducesTheUninterruptedRun) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train/skimage");
  TrainerOptions a = TinyDescriptorOptions(test::TempDir(), 64);
  a.num_pairs = 2 * 4;
  const TrainResult full = TrainDescriptor(a);
  TrainerOptions b = a;
  b.output_dir = test::TempDir();
  b.stop_after_steps = 2;
  const TrainResult part1 = TrainDescriptor(b);
  b.stop_after_steps = -1;
  const TrainResult part2 = TrainDescriptor(b);
  ASSERT_EQ(part1.losses.size() + part2.losses.size(), full.losses.size());
  for (size_t k = 0; k < full.losses.size(); ++k) {
    const double resumed = k < 2 ? part1.losses[k] : part2.losses[k - 2];
    EXPECT_EQ(resumed, full.losses[k]) << "step " << k;
  }
  const io::StateDict wa = io::LoadStateDict(full.exported), wb = io::LoadStateDict(part2.exported);
  ASSERT_EQ(wa.size(), wb.size());
  for (size_t k = 0; k < wa.size(); ++k)
    EXPECT_TRUE(at::equal(wa.entries[k].second, wb.entries[k].second)) << wa.entries[k].first;
}

// Mixing MegaDepth-layout scenes and homography pairs is one switch; both trainers take it.
TEST(TrainerShared, MixesSceneAndHomographyPairs) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train");
  DEDODE_REQUIRE_SHARED("datasets/photos/train/skimage");
  TrainerOptions o = TinyOptions(test::TempDir(), 64);
  o.num_pairs = 2 * 6;
  o.homography.photos_dir = test::Shared("datasets/photos/train/skimage");
  o.homography.width = o.homography.height = 64;
  o.homography.cache_side = 128;
  o.homography.max_detections = 300;  // equal to the scenes' so batches keep one shape
  o.homography_fraction = 0.5;
  const TrainResult r = TrainDetector(o);
  EXPECT_EQ(r.losses.size(), 6u);
  std::ifstream m(o.output_dir + "/metrics.jsonl");
  std::set<std::string> sources;
  for (std::string line; std::getline(m, line);) {
    const auto j = nlohmann::json::parse(line);
    if (j.contains("source")) sources.insert(j["source"].get<std::string>());
  }
  EXPECT_EQ(sources, (std::set<std::string>{"homography", "megadepth"}));
}

// Hostile training configs (forked, as the readers' hostile-input tests): a file too big to
// be a config, 1 MiB of nesting, 60,000 keys, binary junk, numbers out of their field's
// range: one clear error each, no crash, peak memory growth under 200 MiB; an integer
// written as 4.0 is read as 4.
TEST(TrainerConfig, HostileFilesAreRefusedWithBoundedMemory) {
  const std::string dir = test::TempDir();
  const std::vector<std::pair<std::string, std::string>> cases{
      {std::string(3 << 20, ' ') + "{}", "is not a training config"},
      {std::string((1 << 20) - 16, '['), "not valid JSON"},
      {[] {
         std::string o = "{";
         for (int i = 0; i < 60000; ++i) o += "\"k" + std::to_string(i) + "\":1,";
         return o + "\"end\":0}";
       }(),
       "unknown option"},
      {std::string("\x89PNG\r\n\x1a\n\0\0\0", 12), "not valid JSON"},
      // Found by fuzz_model_files: a number beyond the field's type (was undefined behaviour).
      {"{\"batch_size\": 51222222222222222222}", "is not an integer in"},
      {"{\"batch_size\": 2.5}", "is not an integer in"},
      {"{\"batch_size\": -3000000000}", "is not an integer in"},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    const std::string path = dir + "/c" + std::to_string(i) + ".json";
    test::WriteBytes(path, cases[i].first);
    const test::IsolatedRun r = test::RunIsolated([&] { (void)ReadTrainerConfig(path); });
    SCOPED_TRACE("case " + std::to_string(i));
    EXPECT_EQ(r.signal, 0);
    EXPECT_TRUE(r.threw);
    EXPECT_NE(r.message.find(cases[i].second), std::string::npos) << r.message;
    EXPECT_NE(r.message.find(path), std::string::npos) << r.message;
    EXPECT_LT(r.rss_growth_mib, 200);
    EXPECT_LT(r.seconds, 20);
  }
  test::WriteBytes(dir + "/ok.json", "{\"batch_size\": 4.0, \"encoder_lr\": 0.5}");
  const TrainerOptions o = ReadTrainerConfig(dir + "/ok.json");
  EXPECT_EQ(o.batch_size, 4);
  EXPECT_FLOAT_EQ(float(o.encoder_lr), 0.5f);
}

// Descriptor training with the config `cfg` (written to <dir>/c.json) fails with an E
// whose message contains every needle.
template <typename E>
void ExpectDescriptorConfigError(const std::string& dir, const nlohmann::json& cfg,
                                 std::initializer_list<const char*> needles) {
  SCOPED_TRACE(cfg.dump());
  std::ofstream(dir + "/c.json") << cfg.dump();
  test::ExpectError<E>(
      [&] {
        TrainerOptions o = ReadTrainerConfig(dir + "/c.json", TrainerOptions::Descriptor());
        o.output_dir = dir + "/run";
        o.progress = false;
        TrainDescriptor(o);
      },
      needles);
}

// Each bad config gives one clear error, of the type of its kind: bad options are
// std::invalid_argument, files that are missing or wrong std::runtime_error.
TEST(TrainerShared, BadDescriptorConfigsGiveClearErrors) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train/skimage");
  const std::string dir = test::TempDir();
  const std::string photos = test::Shared("datasets/photos/train/skimage");
  const nlohmann::json ok = {
      {"preset", "tiny"},
      {"num_pairs", 2},
      {"batch_size", 2},
      {"eval_pairs", 0},
      {"descriptor", {{"detector", TinyDetectorFile()}}},
      {"homography", {{"photos_dir", photos}, {"width", 64}, {"height", 64}, {"cache_side", 128}}}};
  nlohmann::json c = ok;
  c["descriptor"]["num_keypoint"] = 10;
  ExpectDescriptorConfigError<std::invalid_argument>(dir, c, {"unknown option 'num_keypoint'"});
  c = ok;
  c["descriptor"]["detector"] = dir + "/no_such_detector.pth";
  ExpectDescriptorConfigError<std::runtime_error>(dir, c, {"no_such_detector.pth", "not found"});
  c = ok;
  c["homography"]["photos_dir"] = test::TempDir();
  ExpectDescriptorConfigError<std::runtime_error>(dir, c, {"no photos"});
  c = ok;
  c["task"] = "detector";
  ExpectDescriptorConfigError<std::invalid_argument>(dir, c, {"this command trains the descriptor"});
  c = ok;
  c["descriptor"]["detector"] = "";
  ExpectDescriptorConfigError<std::invalid_argument>(dir, c, {"descriptor.detector"});
  // A descriptor file as the detector.
  TrainerOptions t = TinyDescriptorOptions(test::TempDir(), 64);
  t.num_pairs = 2;
  const TrainResult trained = TrainDescriptor(t);
  c = ok;
  c["descriptor"]["detector"] = trained.exported;
  ExpectDescriptorConfigError<std::runtime_error>(dir, c, {"not a DeDoDe detector", "descriptor"});
  // Descriptor dimension mismatch between the architecture and init_weights (32-d file).
  c = ok;
  c["arch"] = {{"dim", 16}};
  c["init_weights"] = trained.exported;
  ExpectDescriptorConfigError<std::runtime_error>(dir, c, {"decoder.layers"});
}

}  // namespace
}  // namespace dedode::train
