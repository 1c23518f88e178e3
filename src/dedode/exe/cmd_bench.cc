// `dedode bench`: per-stage timings of the inference pipeline (median over runs), achieved
// GFLOP/s of the networks against their convolution FLOP count, and peak RSS.
#include <ATen/ATen.h>
#include <c10/core/InferenceMode.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <iomanip>
#include <iostream>
#include <map>
#include <memory>
#include <sstream>

#include "dedode/exe/common.h"
#include "dedode/exe/commands.h"
#include "dedode/feature/describe.h"
#include "dedode/util/allocator.h"
#include "dedode/util/stopwatch.h"
#include "dedode/util/weights.h"

namespace dedode::exe {
namespace {

using util::Clock;
const auto Ms = util::MsSince;

struct BenchFlags {
  CommonFlags common;
  feature::MatcherOptions matcher;
  std::string image;
  int runs = 3;
  std::string match_sizes = "10000,30000";
  std::string output;
};

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0 : v[v.size() / 2];
}

int RunBench(BenchFlags& f) {
  const feature::ExtractorOptions opts = Finalize(f.common);
  if (f.runs < 1) throw std::invalid_argument("--runs must be >= 1");
  const c10::Device dev = feature::ParseDevice(opts.device);
  const models::Precision prec = models::ParsePrecision(opts.precision);
  std::map<std::string, std::vector<double>> t;
  auto t0 = Clock::now();
  auto det = LoadDetectorFromFlags(f.common);
  auto desc = LoadDescriptorFromFlags(f.common);
  const models::FusedNet fdet = models::FusedNet::FromDetector(*det, prec, dev);
  const models::FusedNet fdesc = models::FusedNet::FromDescriptor(*desc, prec, dev);
  t["load"].push_back(Ms(t0));
  io::PreparedImage img;
  for (int r = 0; r < f.runs; ++r) {
    t0 = Clock::now();
    img = io::PrepareImage(f.image, opts.size);
    t["preprocess"].push_back(Ms(t0));
  }
  const at::Tensor x = img.tensor.to(dev);
  const int64_t H = x.size(2), W = x.size(3);
  c10::InferenceMode guard;
  auto sync = [&] {
    if (dev.is_cuda()) at::zeros({1}, at::TensorOptions().device(dev)).cpu();  // waits for the stream
  };
  for (int r = 0; r <= f.runs; ++r) {  // run 0 is a warm-up
    models::StageTimes s;
    sync();
    t0 = Clock::now();
    const at::Tensor logits = fdet.Forward(x, &s);
    sync();
    const double det_ms = Ms(t0);
    t0 = Clock::now();
    const feature::Keypoints k = feature::SampleKeypoints(feature::ScoreMap(logits), opts.keypoints);
    sync();
    const double samp_ms = Ms(t0);
    models::StageTimes sd;
    t0 = Clock::now();
    at::Tensor grid = fdesc.Forward(x, &sd);
    sync();
    const double desc_ms = Ms(t0);
    t0 = Clock::now();
    const at::Tensor d = feature::SampleDescriptions(grid, k.normalized);
    sync();
    const double ds_ms = Ms(t0);
    grid = at::Tensor();
    if (r == 0) continue;
    t["detector encoder"].push_back(s.encoder_ms);
    t["detector decoder"].push_back(s.decoder_ms);
    t["detector total"].push_back(det_ms);
    t["sampling (top-k)"].push_back(samp_ms);
    t["descriptor encoder"].push_back(sd.encoder_ms);
    t["descriptor decoder"].push_back(sd.decoder_ms);
    t["descriptor total"].push_back(desc_ms);
    t["describe (grid_sample)"].push_back(ds_ms);
    t["detect+describe"].push_back(det_ms + samp_ms + desc_ms + ds_ms);
  }
  std::stringstream sizes(f.match_sizes);
  std::string tok;
  std::vector<int64_t> match_n;
  while (std::getline(sizes, tok, ','))
    if (!tok.empty()) match_n.push_back(std::stoll(tok));
  at::manual_seed(0);
  for (int64_t n : match_n) {
    const at::Tensor a = at::randn({n, 256}, at::TensorOptions().device(dev));
    const at::Tensor b = (a.index_select(0, at::randperm(n, at::TensorOptions().dtype(at::kLong).device(dev))) +
                          0.3 * at::randn({n, 256}, at::TensorOptions().device(dev)));
    for (int r = 0; r < f.runs; ++r) {
      sync();
      t0 = Clock::now();
      feature::DualSoftmaxMatch(a, b, f.matcher);
      sync();
      t["match " + std::to_string(n) + "x" + std::to_string(n)].push_back(Ms(t0));
    }
  }
  const double det_flops = fdet.ConvFlops(H, W), desc_flops = fdesc.ConvFlops(H, W);
  nlohmann::json j;
  j["image"] = f.image;
  j["size"] = {W, H};
  j["num_keypoints"] = opts.keypoints.num_keypoints;
  j["device"] = opts.device;
  j["precision"] = opts.precision;
  j["threads"] = at::get_num_threads();
  j["detector_gflop"] = det_flops / 1e9;
  j["descriptor_gflop"] = desc_flops / 1e9;
  std::cout << "dedode bench: " << W << "x" << H << ", " << opts.keypoints.num_keypoints << " keypoints, "
            << opts.device << ", " << opts.precision << ", " << at::get_num_threads() << " threads, median of "
            << f.runs << " runs\n";
  std::cout << "| stage | median ms | GFLOP/s |\n|---|---|---|\n";
  for (const auto& [name, v] : t) {
    const double m = Median(v);
    double gf = 0;
    if (name == "detector total") gf = det_flops / m / 1e6;
    if (name == "descriptor total") gf = desc_flops / m / 1e6;
    std::cout << "| " << name << " | " << std::fixed << std::setprecision(1) << m << " | ";
    if (gf > 0) std::cout << std::setprecision(1) << gf;
    std::cout << " |\n";
    j["median_ms"][name] = m;
  }
  j["peak_rss_mib"] = util::PeakRssMiB();
  std::cout << "convolutions: detector " << std::setprecision(1) << det_flops / 1e9 << " GFLOP, descriptor "
            << desc_flops / 1e9 << " GFLOP; peak RSS " << util::PeakRssMiB() << " MiB\n";
  if (!f.output.empty()) WriteText(f.output, j.dump(1) + "\n");
  return 0;
}

}  // namespace

void RegisterBench(CLI::App& app, Action* run) {
  auto f = std::make_shared<BenchFlags>();
  auto* sub = app.add_subcommand("bench", "Per-stage timings, GFLOP/s and peak RSS of detect / describe / match");
  sub->add_option("image", f->image, "Image to run on")->required();
  AddCommonFlags(*sub, f->common, /*descriptor_default=*/true);
  AddMatcherFlags(*sub, f->matcher);
  sub->add_option("--runs", f->runs, "Timed runs per stage (median reported; one warm-up)")->capture_default_str();
  sub->add_option("--match-sizes", f->match_sizes, "Comma list of N for N x N matching of random descriptions")
      ->capture_default_str();
  sub->add_option("-o,--output", f->output, "Write the results as JSON");
  sub->callback([run, f] { *run = [f] { return RunBench(*f); }; });
}

}  // namespace dedode::exe
