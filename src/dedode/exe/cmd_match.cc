#include <ATen/ATen.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cmath>
#include <future>
#include <iomanip>
#include <iostream>
#include <memory>
#include <sstream>
#include <utility>

#include "dedode/exe/commands.h"
#include "dedode/exe/common.h"
#include "dedode/feature/draw_matches.h"
#include "dedode/feature/steered_feature_matcher.h"
#include "dedode/geometry/pixel_convention.h"
#include "dedode/geometry/pose.h"
#include "dedode/io/npy.h"
#include "dedode/models/load_preset.h"
#include "dedode/models/weights.h"
#include "dedode/util/process_stats.h"

namespace dedode::exe {
namespace {

struct MatchFlags {
  CommonFlags common;
  MatchingFlags matching;                    // --matcher, --lightglue, --threshold, ...
  std::string image_a, image_b;              // positional
  std::string output;                        // -o: .json, .npy or .txt
  std::string viz;                           // --viz: .png / .jpg
  geometry::FundamentalOptions fundamental;  // --fundamental-px: the geometric check (0 = off)
  SteerFlags steer;                          // --steerer ("" = the descriptor's), --steer-mode, --steer-subset
};

int RunMatch(MatchFlags& f) {
  if (!(f.fundamental.pixel_threshold >= 0))
    throw std::invalid_argument("--fundamental-px must be >= 0 (0 = no geometric check)");
  const feature::ExtractorOptions opts = Finalize(f.common);
  // --matcher auto: LightGlue where weights for the descriptor are named or found
  // (models::AutoMatcherFor), dual-softmax otherwise. Either runs with the descriptor's own
  // steerer unless --steerer says otherwise (LightGlue: feature/steered_lightglue.h).
  if (f.matching.matcher == "auto" && f.matching.lightglue != "auto") f.matching.matcher = "lightglue";
  if (f.matching.matcher == "auto") f.matching.matcher = models::AutoMatcherFor(f.common.descriptor);
  // The default steerer comes from the resolved file: its official name (B-C4 ->
  // B_C4_Perm_...) or the bundled S.
  const std::string steer_spec = ResolveSteerFlags(f.steer, f.common.descriptor, "match");
  const bool steered = !steer_spec.empty();
  const std::string ext = Extension(f.output);
  if (!f.output.empty() && ext != ".json" && ext != ".npy" && ext != ".txt")
    throw std::invalid_argument("-o must end in .json, .npy or .txt, got '" + f.output + "'");
  if (f.common.descriptor.empty()) throw std::invalid_argument("match needs --descriptor");
  auto t0 = util::Clock::now();
  // Cold start: reading and parsing the two checkpoints and decoding the two images run
  // at once (each mostly on one core), not one after the other.
  auto descriptor_load = std::async(std::launch::async, [&] { return LoadDescriptorFromFlags(f.common); });
  auto image_a = std::async(std::launch::async, [&] { return io::PrepareImage(f.image_a, opts.size); });
  auto image_b = std::async(std::launch::async, [&] { return io::PrepareImage(f.image_b, opts.size); });
  auto matcher_load = std::async(std::launch::async, [&] {
    return MakeMatcherFromFlags(f.matching, f.common.descriptor, opts.device, f.common.download);
  });
  auto detector = LoadDetectorFromFlags(f.common);
  auto descriptor = descriptor_load.get();
  const std::shared_ptr<const feature::FeatureMatcher> matcher = matcher_load.get();
  const io::PreparedImage ia = image_a.get();
  const io::PreparedImage ib = image_b.get();
  const double load_ms = util::MsSince(t0);
  t0 = util::Clock::now();
  feature::Extractor ex(std::move(detector), std::move(descriptor), opts);  // moved: the engine keeps the only weights
  const double engine_ms = util::MsSince(t0);
  feature::ExtractionProfile pa_prof, pb_prof;
  const feature::ImageFeatures fa = ex.Extract(ia, &pa_prof);
  std::cout << "engine: " << ex.EngineSummary() << "\n";
  const feature::ImageFeatures fb = ex.Extract(ib, &pb_prof);
  t0 = util::Clock::now();
  feature::Matches m;
  int64_t layers = 0;
  int steer_power = -1;  // steered: A turned by 2 pi power / order (-1: max-sim, no single turn)
  std::vector<feature::LevelPairEstimate> levels;  // multi-scale: the level pairs tried, the matched one first
  if (!steered) {
    const feature::FeatureMatch fm = matcher->Match(fa, fb);
    m = fm.matches;
    layers = fm.layers_run;
    levels = fm.levels;
  } else {
    const feature::Steerer steerer = feature::MakeSteerer(steer_spec, ex.descriptor_dim());
    const feature::SteeredFeatureMatch sm = feature::MatchSteered(*matcher, fa, fb, steerer, f.steer.steering);
    m = sm.match.matches;
    layers = sm.match.layers_run;
    levels = sm.match.levels;
    steer_power = sm.power;
    std::cout << "steerer: " << steerer.name << " (order " << steerer.order << "), "
              << f.steer.steering.Summary(matcher->type());
    if (matcher->type() == feature::MatcherType::kLightGlue)
      std::cout << ": A turned by " << 360.0 * sm.power / steerer.order << " degrees before LightGlue";
    else if (sm.power >= 0)
      std::cout << ": A rotated by " << 360.0 * sm.power / steerer.order << " degrees";
    std::cout << "\n";
  }
  const double match_ms = util::MsSince(t0);
  const at::Tensor idx = m.indices.to(at::kCPU);
  const at::Tensor prob = m.probabilities.to(at::kCPU);
  const at::Tensor pa = fa.keypoints.index_select(0, idx.select(1, 0));
  const at::Tensor pb = fb.keypoints.index_select(0, idx.select(1, 1));
  std::cout << "keypoints: " << fa.keypoints.size(0) << " (A), " << fb.keypoints.size(0) << " (B)\n";
  if (!levels.empty())
    std::cout << "pyramid levels matched: " << feature::LevelPairSummary(levels, matcher->options().levels) << "\n";
  if (!steered || matcher->type() == feature::MatcherType::kLightGlue) {
    std::cout << "matcher: " << matcher->Summary();
    if (matcher->type() == feature::MatcherType::kLightGlue) std::cout << "; " << layers << " layers ran";
    std::cout << "\n";
  }
  std::cout << "matches: " << idx.size(0) << "\n"
            << std::fixed << std::setprecision(1) << "time [ms]: load (networks + images) " << load_ms << ", engine "
            << engine_ms << ", detect " << pa_prof.detect_ms + pb_prof.detect_ms << ", describe "
            << pa_prof.describe_ms + pb_prof.describe_ms << ", match " << match_ms << "\n";
  // The uncalibrated two-view check: matches consistent with one fundamental matrix.
  at::Tensor va = pa, vb = pb;
  geometry::FundamentalResult fr;
  const bool check = f.fundamental.pixel_threshold > 0;
  if (check) {
    fr = geometry::EstimateFundamental(geometry::PointsOf(pa), geometry::PointsOf(pb), f.fundamental);
    std::vector<int64_t> keep;
    for (size_t k = 0; k < fr.inliers.size(); ++k)
      if (fr.inliers[k]) keep.push_back(int64_t(k));
    const at::Tensor ki = at::tensor(keep, at::kLong);
    va = pa.index_select(0, ki);
    vb = pb.index_select(0, ki);
    std::cout << std::defaultfloat << "fundamental-matrix RANSAC (" << f.fundamental.pixel_threshold
              << " px): " << fr.num_inliers << " inliers of " << idx.size(0) << " matches"
              << (fr.success ? "" : " (no estimate: fewer than 15 matches or a degenerate set)") << "\n";
  }
  if (!f.output.empty()) {
    if (ext == ".npy") {
      io::WriteNpy(at::cat({pa, pb, prob.unsqueeze(1)}, 1), f.output);
    } else if (ext == ".txt") {
      std::ostringstream s;
      s << "# x_a y_a x_b y_b probability (original-image pixels, pixel centres at i+0.5)\n";
      auto a = pa.accessor<float, 2>(), b = pb.accessor<float, 2>();
      auto p = prob.accessor<float, 1>();
      s << std::setprecision(3);
      for (int64_t k = 0; k < idx.size(0); ++k)
        s << a[k][0] << " " << a[k][1] << " " << b[k][0] << " " << b[k][1] << " " << std::setprecision(5) << p[k]
          << std::setprecision(3) << "\n";
      WriteText(f.output, s.str());
    } else {
      nlohmann::json j;
      j["image_a"] = f.image_a;
      j["image_b"] = f.image_b;
      j["detector"] = f.common.detector;  // the models that ran ("auto" resolved)
      j["descriptor"] = f.common.descriptor;
      const bool lightglue = matcher->type() == feature::MatcherType::kLightGlue;
      j["matcher"] = lightglue ? (steered ? "lightglue (steered)" : "lightglue")
                               : (steered ? "dual-softmax (steered)" : "dual-softmax");
      j["matcher_summary"] = steered && !lightglue ? std::string("steerer ") + steer_spec : matcher->Summary();
      if (steered) {
        j["steerer"] = steer_spec;
        if (steer_power >= 0) j["steer_power"] = steer_power;  // A turned by 2 pi power / order
      }
      if (lightglue) {
        j["lightglue"] = f.matching.lightglue == "auto" ? models::DefaultLightGlueFor(f.common.descriptor)
                                                        : f.matching.lightglue;  // "auto" resolved to its alias
        j["layers_run"] = layers;
      }
      j["size_a"] = {fa.width, fa.height};
      j["size_b"] = {fb.width, fb.height};
      j["num_keypoints"] = {fa.keypoints.size(0), fb.keypoints.size(0)};
      j["num_matches"] = idx.size(0);
      if (!levels.empty())  // the pyramid levels matched (float32 scales, rounded as given)
        j["levels"] = {std::round(levels[0].scale_a * 1e6) / 1e6, std::round(levels[0].scale_b * 1e6) / 1e6};
      if (check) {
        j["fundamental_px"] = f.fundamental.pixel_threshold;
        j["num_inliers_fundamental"] = fr.num_inliers;
        j["inliers_fundamental"] = fr.inliers;
      }
      j["convention"] = "pixel coordinates (x, y) of the original images; pixel i spans [i, i+1), centre i+0.5";
      nlohmann::json rows = nlohmann::json::array(), ids = nlohmann::json::array(), ps = nlohmann::json::array();
      auto a = pa.accessor<float, 2>(), b = pb.accessor<float, 2>();
      auto ii = idx.accessor<int64_t, 2>();
      auto p = prob.accessor<float, 1>();
      for (int64_t k = 0; k < idx.size(0); ++k) {
        rows.push_back({a[k][0], a[k][1], b[k][0], b[k][1]});
        ids.push_back({ii[k][0], ii[k][1]});
        ps.push_back(p[k]);
      }
      j["matches"] = std::move(rows);
      j["indices"] = std::move(ids);
      j["probabilities"] = std::move(ps);
      WriteText(f.output, j.dump() + "\n");
    }
  }
  if (!f.viz.empty()) {
    feature::MatchVizOptions vo;
    vo.caption = std::to_string(idx.size(0)) + " matches (" + feature::MatcherTypeName(matcher->type()) +
                 (steered ? ", steered" : "") + ")";
    if (check) {
      std::ostringstream px;
      px << f.fundamental.pixel_threshold;
      vo.caption +=
          ", " + std::to_string(fr.num_inliers) + " fundamental-matrix RANSAC inliers (" + px.str() + " px) shown";
    }
    feature::WriteImage(f.viz, feature::DrawMatches(ia.rgb, va, ib.rgb, vb, vo));
  }
  return 0;
}

}  // namespace

void RegisterMatch(CLI::App& app, Action* run) {
  auto f = std::make_shared<MatchFlags>();
  auto* sub = app.add_subcommand("match", "Detect, describe and match keypoints between two images");
  sub->add_option("image_a", f->image_a, "First image")->required();
  sub->add_option("image_b", f->image_b, "Second image")->required();
  AddCommonFlags(*sub, f->common, /*descriptor_default=*/true);
  AddMatchingFlags(*sub, f->matching);
  sub->add_option("-o,--output", f->output,
                  "Matches: .json (with the RANSAC inlier flags), .npy (float32 K x 5: x_a, y_a, x_b, y_b, p; p = the "
                  "dual-softmax probability or LightGlue's matching score) or .txt; all matches");
  sub->add_option("--fundamental-px", f->fundamental.pixel_threshold,
                  "Fundamental-matrix RANSAC threshold in pixels: counts (and --viz draws) the matches consistent "
                  "with one two-view geometry; 0 = off")
      ->capture_default_str();
  AddSteerFlags(*sub, f->steer,
                "Rotation steerer: C4, SO2[:order] (default order 8), a steerer file[:order], none, or auto; default "
                "(auto): the descriptor's (B-C4/G-C4: C4, B-SO2/G-SO2 and the bundled S: SO2:8), else none. With "
                "LightGlue the turn is estimated on subsets first and A turned by it before LightGlue runs");
  sub->add_option("--viz", f->viz,
                  "Draw the matches side by side into this image (.png/.jpg); with the RANSAC check on, its inliers");
  sub->callback([run, f] { *run = [f] { return RunMatch(*f); }; });
}

}  // namespace dedode::exe
