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
#include "dedode/util/device.h"
#include "dedode/util/process_stats.h"
#include "dedode/models/weights.h"
#include "dedode/models/fused_net.h"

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
  if (!feature::IsSingleScale(opts.scales))
    throw std::invalid_argument(
        "bench times the networks at one size: drop --scales (time a pyramid with --size per level, or `match`)");
  const c10::Device dev = opts.device;
  const models::Precision prec = opts.precision;
  const models::EncoderConv enc = opts.encoder_conv;
  std::map<std::string, std::vector<double>> t;
  auto t0 = Clock::now();
  auto det = LoadDetectorFromFlags(f.common);
  auto desc = LoadDescriptorFromFlags(f.common);
  const models::FusedNet fdet = models::FusedNet::FromDetector(*det, prec, dev, enc);
  const models::FusedNet fdesc = models::FusedNet::FromDescriptor(*desc, prec, dev, enc);
  t["load"].push_back(Ms(t0));
  io::PreparedImage img;
  for (int r = 0; r < f.runs; ++r) {
    t0 = Clock::now();
    img = io::PrepareImage(f.image, opts.size);
    t["preprocess"].push_back(Ms(t0));
  }
  const at::Tensor x = img.tensor.to(dev);
  const int64_t H = x.size(2), W = x.size(3);
  const double rss_loaded = util::CurrentRssMiB();
  util::ResetPeakRss();
  c10::InferenceMode guard;
  auto sync = [&] {
    if (dev.is_cuda()) at::zeros({1}, at::TensorOptions().device(dev)).cpu();  // waits for the stream
  };
  at::Tensor last_keypoints;               // of the last timed run, for the accuracy comparison
  util::CachingAllocatorStats alloc_warm;  // after the warm-up run
  for (int r = 0; r <= f.runs; ++r) {      // run 0 is a warm-up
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
    fdesc.Describe(x, k.normalized, &sd);
    sync();
    const double desc_ms = Ms(t0);
    last_keypoints = k.normalized;
    if (r == 0) {  // the cold run: first touch of the activations, oneDNN primitive creation
      t["first run: detector"].push_back(det_ms);
      t["first run: descriptor"].push_back(desc_ms);
      t["first run: detect+describe"].push_back(det_ms + samp_ms + desc_ms);
      alloc_warm = util::GetCachingAllocatorStats();
      continue;
    }
    t["detector encoder"].push_back(s.encoder_ms);
    t["detector decoder"].push_back(s.decoder_ms);
    t["detector total"].push_back(det_ms);
    t["sampling (top-k)"].push_back(samp_ms);
    t["descriptor encoder"].push_back(sd.encoder_ms);
    t["descriptor decoder"].push_back(sd.decoder_ms);
    t["descriptor total"].push_back(desc_ms);
    t["describe (sampling at keypoints, in decoder)"].push_back(sd.sample_ms);
    t["detect+describe"].push_back(det_ms + samp_ms + desc_ms);
  }
  const double rss_pipeline = util::PeakRssMiB();  // networks loaded + detect + describe
  const util::CachingAllocatorStats alloc_end = util::GetCachingAllocatorStats();
  nlohmann::json accuracy;
  if (prec != models::Precision::kFloat32 ||
      models::ResolveEncoderConv(prec, enc, dev) == models::EncoderConv::kWinograd) {
    // Reduced precision (or Winograd) vs the fp32 direct engine on the same image: share of
    // the fp32 top-k keypoints found at the same pixel, and the cosine similarity of
    // descriptions at the fp32 keypoints.
    const models::FusedNet det32 =
        models::FusedNet::FromDetector(*det, models::Precision::kFloat32, dev, models::EncoderConv::kDirect);
    const models::FusedNet desc32 =
        models::FusedNet::FromDescriptor(*desc, models::Precision::kFloat32, dev, models::EncoderConv::kDirect);
    const feature::Keypoints k32 = feature::SampleKeypoints(feature::ScoreMap(det32.Forward(x)), opts.keypoints);
    auto pixel_ids = [&](const at::Tensor& n) {
      const at::Tensor p = feature::ToPixelCoords(n[0].cpu(), int(W), int(H)).floor().to(at::kLong);
      return p.select(1, 1) * W + p.select(1, 0);
    };
    const double same =
        at::isin(pixel_ids(k32.normalized), pixel_ids(last_keypoints)).to(at::kDouble).mean().item<double>();
    const at::Tensor da = desc32.Describe(x, k32.normalized)[0], db = fdesc.Describe(x, k32.normalized)[0];
    const double cos = at::cosine_similarity(da.cpu(), db.cpu(), 1).mean().item<double>();
    accuracy["topk_identical_to_fp32"] = same;
    accuracy["description_cosine_to_fp32"] = cos;
    std::cout << "accuracy vs fp32 direct: " << std::setprecision(2) << std::fixed << same * 100 << "% of the fp32 top-"
              << opts.keypoints.num_keypoints << " keypoints identical; description cosine similarity "
              << std::setprecision(4) << cos << " (mean over the fp32 keypoints)\n";
  }
  std::map<std::string, double> match_extra_mib;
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
    const double before = util::CurrentRssMiB();
    const size_t live_before = util::GetCachingAllocatorStats().live_bytes;
    util::ResetPeakRss();
    util::ResetPeakLiveBytes();
    for (int r = 0; r < f.runs; ++r) {
      sync();
      t0 = Clock::now();
      feature::DualSoftmaxMatch(a, b, f.matcher);
      sync();
      t["match " + std::to_string(n) + "x" + std::to_string(n)].push_back(Ms(t0));
    }
    // The larger of the RSS growth and the blocks the matcher held at once (the latter
    // counts memory reused from the cache of the networks' activations too).
    const double held = double(util::GetCachingAllocatorStats().peak_live_bytes - live_before) / (1 << 20);
    match_extra_mib["match " + std::to_string(n) + "x" + std::to_string(n)] =
        std::max(util::PeakRssMiB() - before, held);
  }
  const double det_flops = fdet.ConvFlops(H, W), desc_flops = fdesc.ConvFlops(H, W);
  // Conv peak probe (the reference): a 256 -> 256 3x3 convolution on a 196 x 196
  // NHWC map (the encoder's scale-4 shape) through oneDNN, in the run's dtype.
  double probe_gflops = 0;
  {
    const auto o = at::TensorOptions().device(dev).dtype(models::PrecisionDtype(prec));
    const at::Tensor px = at::randn({1, 256, 196, 196}, o).contiguous(at::MemoryFormat::ChannelsLast);
    const at::Tensor pw = (at::randn({256, 256, 3, 3}, o) * 0.02).contiguous(at::MemoryFormat::ChannelsLast);
    std::vector<double> ms;
    for (int r = 0; r < 6; ++r) {
      sync();
      t0 = Clock::now();
      at::conv2d(px, pw, {}, 1, 1);
      sync();
      if (r > 0) ms.push_back(Ms(t0));
    }
    probe_gflops = 2.0 * 196 * 196 * 256 * 256 * 9 / Median(ms) / 1e6;
  }
  nlohmann::json j;
  j["image"] = f.image;
  j["size"] = {W, H};
  j["num_keypoints"] = opts.keypoints.num_keypoints;
  j["device"] = util::DeviceName(opts.device);
  j["precision"] = models::PrecisionName(opts.precision);
  j["threads"] = at::get_num_threads();
  j["kernel_threads"] = util::CpuKernelThreads();  // what our own kernels' parallel_for uses
  j["encoder_conv"] = models::EncoderConvName(opts.encoder_conv);
  const std::string det_engine = fdet.EngineSummary(H, W), desc_engine = fdesc.EngineSummary(H, W);
  j["engine"]["detector"] = det_engine;
  j["engine"]["descriptor"] = desc_engine;
  j["detector_gflop"] = det_flops / 1e9;
  j["descriptor_gflop"] = desc_flops / 1e9;
  std::cout << "dedode bench: " << W << "x" << H << ", " << opts.keypoints.num_keypoints << " keypoints, "
            << util::DeviceName(opts.device) << ", " << models::PrecisionName(opts.precision) << ", "
            << at::get_num_threads() << " threads (own kernels: " << util::CpuKernelThreads() << "), median of "
            << f.runs << " runs\n"
            << "detector: " << det_engine << "\ndescriptor: " << desc_engine << "\n";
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
  if (!accuracy.empty()) j["accuracy"] = accuracy;
  j["rss_after_load_mib"] = rss_loaded;
  j["peak_rss_detect_describe_mib"] = rss_pipeline;
  // Large blocks the timed runs had to map anew (each is page-faulted and zeroed again).
  j["allocator_misses_timed_runs"] = alloc_end.misses - alloc_warm.misses;
  j["allocator_hits_timed_runs"] = alloc_end.hits - alloc_warm.hits;
  j["allocator_mapped_mib_until_warm"] = double(alloc_warm.mapped_bytes) / (1 << 20);  // load + first run
  std::cout << "caching allocator, timed runs: " << alloc_end.hits - alloc_warm.hits << " hits, "
            << alloc_end.misses - alloc_warm.misses << " misses (blocks mapped anew); loading + warm-up mapped "
            << alloc_warm.mapped_bytes / (1 << 20) << " MiB in " << alloc_warm.mapped_blocks << " blocks\n";
  const double det_gflops = det_flops / Median(t["detector total"]) / 1e6;
  std::cout << "convolutions: detector " << std::setprecision(1) << det_flops / 1e9 << " GFLOP, descriptor "
            << desc_flops / 1e9 << " GFLOP\n";
  std::cout << "conv peak probe (256 -> 256 3x3, 196x196 NHWC): " << probe_gflops << " GFLOP/s; detector at "
            << std::setprecision(0) << 100.0 * det_gflops / probe_gflops << "% of it\n"
            << std::setprecision(1);
  j["conv_probe_gflops"] = probe_gflops;
  j["detector_share_of_probe"] = det_gflops / probe_gflops;
  std::cout << "RSS: " << rss_loaded << " MiB after loading, peak " << rss_pipeline << " MiB over detect + describe\n";
  for (const auto& [name, mib] : match_extra_mib) {
    std::cout << "peak extra RSS, " << name << ": " << mib << " MiB\n";
    j["peak_extra_rss_mib"][name] = mib;
  }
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
