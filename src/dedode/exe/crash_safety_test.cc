// Crash safety: writers killed with SIGKILL mid-write leave the previous file intact, and
// training resumes from what the killed run committed.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <ATen/ATen.h>

#include <algorithm>
#include <chrono>
#include <functional>
#include <filesystem>
#include <fstream>
#include <thread>

#include "dedode/io/checkpoint.h"
#include "dedode/util/test_util.h"

namespace dedode {
namespace {

namespace fs = std::filesystem;

// Starts `command` through /bin/sh (a fresh process: no fork of this one's threads).
pid_t Start(const std::string& command, const std::string& log) { return test::SpawnShell(command, log); }

// Polls `ready` every 10 ms for up to `seconds`.
bool WaitFor(const std::function<bool()>& ready, double seconds) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (std::chrono::steady_clock::now() < end) {
    if (ready()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

int CountSteps(const fs::path& ckpt) {
  int n = 0;
  if (fs::is_directory(ckpt))
    for (const auto& e : fs::directory_iterator(ckpt))
      n += e.path().filename().string().rfind("step_", 0) == 0 && e.path().extension() != ".tmp";
  return n;
}

TEST(CrashSafetyShared, TrainingKilledMidRunResumesFromItsLastCheckpoint) {
  DEDODE_REQUIRE_SHARED("datasets/photos/train/skimage");
  const std::string dir = test::TempDir();
  std::string out;
  ASSERT_EQ(test::RunCommand(test::CliPath() + " synth --out " + dir + "/data --textures " +
                                 test::Shared("datasets/photos/train/skimage") +
                                 " --num-scenes 2 --num-images 4 --size 64x64 --supersample 1",
                             &out),
            0)
      << out;
  std::ofstream(dir + "/c.json") << R"({"preset": "tiny", "batch_size": 1, "num_pairs": 400, "eval_pairs": 0,
      "eval_every": 0, "checkpoint_every": 1, "log_every": 1, "progress": false,
      "loss": {"num_matches": 64, "inlier_samples": 256},
      "data": {"data_root": ")" << dir
                                 << R"(/data", "test_scenes": ["synth0001"], "width": 64, "height": 64,
      "shake": 4}})";
  const std::string run = dir + "/run",
                    train = test::CliPath() + " train detector --config " + dir + "/c.json --output " + run;
  const pid_t pid = Start(train, dir + "/first.log");
  // Kill -9 while it writes its checkpoints (one per step).
  const bool started = WaitFor([&] { return CountSteps(run + "/checkpoints") >= 3; }, 300);
  std::this_thread::sleep_for(std::chrono::milliseconds(37));
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(started) << test::ReadBytes(dir + "/first.log");
  ASSERT_TRUE(WIFSIGNALED(status)) << test::ReadBytes(dir + "/first.log");

  // `latest` names a complete checkpoint, loadable through the restricted loader.
  std::string latest;
  std::ifstream(run + "/checkpoints/latest") >> latest;
  ASSERT_FALSE(latest.empty());
  const fs::path ck = fs::path(run) / "checkpoints" / latest;
  EXPECT_GT(io::LoadStateDict((ck / "model.pth").string()).size(), 10u);
  EXPECT_GT(io::LoadStateDict((ck / "optimizer.pth").string()).size(), 10u);
  const int step = std::stoi(latest.substr(5));
  EXPECT_GE(step, 3);
  EXPECT_FALSE(fs::exists(run + "/dedode_detector_tiny.pth"));

  ASSERT_EQ(test::RunCommand(train + " --steps 2", &out), 0) << out;
  EXPECT_NE(out.find("resuming from " + ck.string() + " at step " + std::to_string(step)), std::string::npos) << out;
  EXPECT_NE(out.find("trained steps " + std::to_string(step) + " .. " + std::to_string(step + 2)), std::string::npos)
      << out;
  // Every metrics line is whole JSON (a line cut by the kill was dropped on resume); NaN
  // metrics are null, never -1.
  std::ifstream m(run + "/metrics.jsonl");
  int lines = 0;
  for (std::string line; std::getline(m, line); ++lines) {
    const nlohmann::json j = nlohmann::json::parse(line);  // throws on a partial line
    for (const auto& [k, v] : j.items())
      if (v.is_number()) {
        EXPECT_NE(v.get<double>(), -1.0) << k << " in " << line;
      }
  }
  EXPECT_GE(lines, step + 2);
}

// 16 MiB of `v`, filled without libtorch's thread pool (safe in a forked child).
at::Tensor Filled(float v) {
  at::Tensor t = at::empty({4 << 20}, at::kFloat);
  std::fill(t.data_ptr<float>(), t.data_ptr<float>() + t.numel(), v);
  return t;
}

TEST(CrashSafety, KilledCheckpointWriterLeavesThePreviousFile) {
  const std::string dir = test::TempDir(), path = dir + "/w.pth";
  io::StateDict a;
  a.entries.emplace_back("w", Filled(1));
  io::SaveStateDict(a, path);
  // A child process rewrites the file (values 2, 3, ...) until it is killed mid-write.
  const pid_t pid = fork();
  if (pid == 0) {
    io::StateDict b;
    for (int v = 2;; ++v) {
      b.entries = {{"w", Filled(float(v))}};
      io::SaveStateDict(b, path);
    }
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(700));
  kill(pid, SIGKILL);
  waitpid(pid, nullptr, 0);
  const io::StateDict r = io::LoadStateDict(path);  // whole: the old or a newer version
  const at::Tensor& w = *r.Find("w");
  ASSERT_EQ(w.numel(), 4 << 20);
  const float first = w.data_ptr<float>()[0];
  EXPECT_GE(first, 1.0f);
  EXPECT_EQ(std::count(w.data_ptr<float>(), w.data_ptr<float>() + w.numel(), first), w.numel());
}

}  // namespace
}  // namespace dedode
