#include <ATen/ATen.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <memory>
#include <sstream>

#include "dedode/eval/homography_benchmark.h"
#include "dedode/feature/steered_lightglue.h"
#include "dedode/feature/steered_matcher.h"
#include "dedode/io/image_list.h"
#include "dedode/eval/pose_benchmark.h"
#include "dedode/exe/common.h"
#include "dedode/exe/commands.h"
#include "dedode/models/weights.h"
#include "dedode/util/interrupt.h"

namespace dedode::exe {
namespace {

geometry::RobustEstimator ParseEstimator(const std::string& s) {
  if (s == "ransac") return geometry::RobustEstimator::kRansac;
  if (s == "magsac") return geometry::RobustEstimator::kMagsacPP;
  throw std::invalid_argument("--estimator must be ransac or magsac, got '" + s + "'");
}

std::shared_ptr<feature::Extractor> MakeExtractor(CommonFlags& c, std::string* model_key) {
  const feature::ExtractorOptions opts = Finalize(c);
  if (c.descriptor.empty()) throw std::invalid_argument("--descriptor is required");
  const std::string &det = c.detector, &desc = c.descriptor;  // resolved paths (Finalize)
  if (model_key)  // the DINOv2 file and its storage dtype matter for descriptor G
    *model_key = eval::FileIdentity(det) + "|" + eval::FileIdentity(desc) + "|" + c.dinov2 + "|" + c.dinov2_dtype;
  return std::make_shared<feature::Extractor>(LoadDetectorFromFlags(c), LoadDescriptorFromFlags(c), opts);
}

// "dedode_detector_S + dedode_descriptor_S": the models that ran (after "auto" resolved).
std::string ModelLabel(const CommonFlags& c) {
  std::string label =
      std::filesystem::path(c.detector).stem().string() + " + " + std::filesystem::path(c.descriptor).stem().string();
  if (!feature::IsSingleScale(c.extractor.scales))  // a pyramid (feature/pyramid_levels.h)
    label += " (scales " + c.scales + ")";
  return label;
}

// "dedode_detector_S + dedode_descriptor_S + LightGlue dedodeb_lightglue" (the matcher only when not dual-softmax).
std::string MethodLabel(const CommonFlags& c, const MatchingFlags& m) {
  std::string label = ModelLabel(c);
  if (m.matcher == "lightglue")
    label += " + LightGlue " + (m.lightglue == "auto" ? models::DefaultLightGlueFor(c.descriptor)
                                                      : std::filesystem::path(m.lightglue).stem().string());
  return label;
}

struct MegaDepthFlags {
  CommonFlags common;
  MatchingFlags matching;
  eval::PoseBenchmarkOptions bench;
  std::string scene_info;  // directory of the LoFTR scene-info files (default: data root)
  std::string pairs;       // pairs_calibrated.txt instead of scene infos
  std::string cache_dir = "dedode_eval_cache";
  std::string estimator = "ransac";
  std::string output;
};

int RunMegaDepth(MegaDepthFlags& f) {
  if (f.bench.data_root.empty()) throw std::invalid_argument("--data-root is required");
  f.bench.pose.estimator = ParseEstimator(f.estimator);
  std::vector<eval::PosePair> pairs;
  if (!f.pairs.empty()) {
    pairs = eval::ReadPairsCalibrated(f.pairs);
  } else {
    const std::string dir = f.scene_info.empty() ? f.bench.data_root : f.scene_info;
    const std::vector<std::string> files =
        std::filesystem::is_regular_file(dir) ? std::vector<std::string>{dir} : eval::MegaDepth1500SceneFiles(dir);
    for (const auto& file : files) {
      if (!std::filesystem::exists(file))
        throw std::runtime_error(file +
                                 " not found: --scene-info must hold LoFTR's five MegaDepth-1500 "
                                 "scene files (0015_0.1_0.3.npz ... 0022_0.5_0.7.npz), or pass --pairs");
      const auto p = eval::ReadLoftrSceneInfo(file);
      pairs.insert(pairs.end(), p.begin(), p.end());
    }
  }
  std::string key;
  auto ex = MakeExtractor(f.common, &key);
  const auto matcher = MakeMatcherFromFlags(f.matching, f.common.descriptor, ex->device(), f.common.download);
  std::cerr << "matcher: " << matcher->Summary() << "\n";
  eval::FeatureCache cache(f.cache_dir, key, ex->options());
  util::StopSignals stop("eval");  // the pair in flight is finished, its images stay in the cache
  const eval::PoseBenchmarkResult r = eval::RunPoseBenchmark(pairs, *ex, *matcher, cache, f.bench);
  const std::string method = MethodLabel(f.common, f.matching);
  std::cout << eval::FormatPoseTable(r, method);
  std::cout << "features: " << r.images_computed << " images computed, " << r.images_cached << " from cache ("
            << (f.cache_dir.empty() ? "disabled" : f.cache_dir) << ")\n";
  if (r.stopped) {
    // A partial table is not the benchmark's answer: it is shown, not written to --output.
    std::cerr << "eval: stopped by " << util::StopSignalName() << " after " << r.num_pairs << " of " << r.num_listed
              << " pairs (the table above covers those only"
              << (f.output.empty() ? "" : "; " + f.output + " not written") << "); "
              << (cache.enabled() ? "the features of their images are kept in " + f.cache_dir +
                                        ": run the same command again to resume"
                                  : "no feature cache (--cache-dir ''): a rerun starts over")
              << "\n";
    return util::StopExitCode();
  }
  if (!f.output.empty()) WriteText(f.output, eval::PoseResultJson(r, method) + "\n");
  return 0;
}

struct HomographyFlags {
  CommonFlags common;
  MatchingFlags matching;
  eval::HomographyBenchmarkOptions bench;
  eval::SiftOptions sift;
  std::string image0, image1, homography;  // one explicit pair
  std::string pairs_list;                  // lines "image0 image1 homography"
  std::string synthetic_from;              // photo folder for generated pairs
  int num_pairs = 20;
  uint64_t seed = 0;
  std::string methods = "dedode,sift";
  std::string estimator = "ransac";
  std::string output;
  bool full_rotations = false;  // --full-rotations: generated pairs rotated by 0-360 degrees, reported per bin
  int rotation_bins = 8;        // --rotation-bins
  bool zoom = false;            // --zoom: generated pairs zoomed in or out by 1 to --max-zoom, reported per bin
  double max_zoom = 4;          // --max-zoom
  int zoom_bins = 4;            // --zoom-bins (equal steps of log zoom)
  std::string steerer;          // --steerer for the dedode-steered method ("" = the descriptor's)
  std::string steer_mode = "max-sim";
  int steer_subset = 0;  // --steer-subset (0: 1000 for subset, kLightGlueTurnSubset for LightGlue)
};

int RunHomography(HomographyFlags& f) {
  f.bench.estimator.estimator = ParseEstimator(f.estimator);
  if (f.full_rotations && f.synthetic_from.empty())
    throw std::invalid_argument("--full-rotations needs --synthetic-from (generated pairs)");
  if (f.zoom && f.synthetic_from.empty())
    throw std::invalid_argument("--zoom needs --synthetic-from (generated pairs)");
  if (f.zoom && f.full_rotations) throw std::invalid_argument("--zoom and --full-rotations are separate benchmarks");
  if (f.rotation_bins < 1 || f.rotation_bins > 72) throw std::invalid_argument("--rotation-bins must be in [1, 72]");
  if (f.zoom_bins < 1 || f.zoom_bins > 16) throw std::invalid_argument("--zoom-bins must be in [1, 16]");
  if (!(f.max_zoom > 1 && f.max_zoom <= 16)) throw std::invalid_argument("--max-zoom must be in (1, 16]");

  std::vector<eval::HomographyPair> pairs;
  auto add = [&](const std::string& a, const std::string& b, const std::string& h) {
    eval::HomographyPair p;
    p.name = std::filesystem::path(a).filename().string() + "-" + std::filesystem::path(b).filename().string();
    p.image0 = io::ReadImageRgb(a);
    p.image1 = io::ReadImageRgb(b);
    for (cv::Mat* m : {&p.image0, &p.image1})
      if (m->depth() != CV_8U) m->convertTo(*m, CV_8U, 1.0 / 257);
    p.H = eval::ReadHomography(h);
    pairs.push_back(p);
  };
  if (!f.image0.empty() || !f.image1.empty() || !f.homography.empty()) {
    if (f.image0.empty() || f.image1.empty() || f.homography.empty())
      throw std::invalid_argument("--image0, --image1 and --homography go together");
    add(f.image0, f.image1, f.homography);
  }
  if (!f.pairs_list.empty()) {
    std::ifstream in(f.pairs_list);
    if (!in) throw std::runtime_error(f.pairs_list + ": cannot open");
    const std::string base = std::filesystem::path(f.pairs_list).parent_path().string();
    auto rel = [&](const std::string& p) { return p.empty() || p[0] == '/' || base.empty() ? p : base + "/" + p; };
    std::string line;
    while (std::getline(in, line)) {
      if (line.empty() || line[0] == '#') continue;
      std::istringstream ss(line);
      std::string a, b, h;
      if (!(ss >> a >> b >> h)) throw std::runtime_error(f.pairs_list + ": expected 'image0 image1 homography'");
      add(rel(a), rel(b), rel(h));
    }
  }
  if (!f.synthetic_from.empty()) {
    eval::SyntheticPairOptions so;
    so.full_rotation = f.full_rotations;
    if (f.zoom) {  // scale alone: small turns and perspective
      so.zoom_benchmark = true;
      so.max_zoom = f.max_zoom;
      so.max_rotation_deg = 10;
      so.max_corner_shift = 0.05;
    }
    auto synth = eval::SyntheticHomographyPairs(io::ListPhotos(f.synthetic_from), f.num_pairs, f.seed, so);
    pairs.insert(pairs.end(), synth.begin(), synth.end());
  }
  if (pairs.empty())
    throw std::invalid_argument("no pairs: give --image0/--image1/--homography, --pairs-list or --synthetic-from");
  // Binned benchmarks: the bin of a pair, and a bin's label.
  const bool binned = f.full_rotations || f.zoom;
  const size_t num_bins = size_t(f.zoom ? f.zoom_bins : f.rotation_bins);
  const auto bin_of = [&](const eval::HomographyPair& p) {
    const double at = f.zoom ? std::log(std::max(p.zoom, 1 / p.zoom)) / std::log(f.max_zoom) : p.rotation_deg / 360.0;
    return std::min(num_bins - 1, size_t(std::max(0.0, at) * double(num_bins)));
  };
  const auto bin_range = [&](size_t b) {  // rotation: degrees; zoom: factors
    const double lo = double(b) / double(num_bins), hi = double(b + 1) / double(num_bins);
    if (f.zoom) return std::make_pair(std::pow(f.max_zoom, lo), std::pow(f.max_zoom, hi));
    return std::make_pair(360.0 * lo, 360.0 * hi);
  };
  // The default steerer is the resolved descriptor's ("auto" may become the bundled S,
  // which has one): resolved first, as `match` does (only when a DeDoDe method runs).
  if (f.methods.find("dedode") != std::string::npos) ResolveModelFlags(f.common);
  const std::string steerer_spec = f.steerer.empty() ? feature::DefaultSteererSpec(f.common.descriptor) : f.steerer;
  std::vector<eval::HomographyMethodResult> results;
  std::vector<std::vector<eval::HomographyMethodResult>> per_bin(num_bins);
  util::StopSignals stop("eval");  // the pair in flight is finished; nothing is cached (the run is short)
  // A stop `where` ("after 3 pairs of X", "between methods"): said once, then the exit code.
  const auto stop_exit = [&](const std::string& where) {
    std::cerr << "eval: stopped by " << util::StopSignalName() << " " << where
              << ": homography results are not kept (nothing was written); run the command again for the table\n";
    return util::StopExitCode();
  };
  const auto pairs_of = [](const eval::HomographyMethodResult& r) {
    return "after " + std::to_string(r.corner_errors.size()) + " pairs of " + r.method;
  };
  std::stringstream ms(f.methods);
  std::string m;
  while (std::getline(ms, m, ',')) {
    if (util::StopRequested()) return stop_exit("between methods");
    std::unique_ptr<eval::HomographyMethod> method;
    if (m == "sift")
      method = eval::MakeSiftMethod(f.sift);
    else if (m == "dedode" || m == "dedode-lightglue") {
      auto ex = MakeExtractor(f.common, nullptr);  // resolves --detector / --descriptor auto
      MatchingFlags mf = f.matching;
      if (m == "dedode-lightglue") mf.matcher = "lightglue";
      // The matcher first: it resolves "auto", which the label reads.
      auto matcher = MakeMatcherFromFlags(mf, f.common.descriptor, ex->device(), f.common.download);
      method = eval::MakeDeDoDeMethod(ex, std::move(matcher), "DeDoDe " + MethodLabel(f.common, mf));
    } else if (m == "dedode-steered") {
      if (steerer_spec.empty())
        throw std::invalid_argument("--methods dedode-steered needs --steerer (this descriptor has no default one)");
      auto ex = MakeExtractor(f.common, nullptr);
      feature::SteeredMatcherOptions so;
      MatchingFlags mf = f.matching;
      mf.matcher = "dual-softmax";
      so.matcher = MakeMatcherFromFlags(mf, f.common.descriptor, ex->device(), false)->options().dual_softmax;
      so.mode = feature::ParseSteerMode(f.steer_mode);
      if (f.steer_subset > 0) so.subset_size = f.steer_subset;
      const feature::Steerer st = feature::MakeSteerer(steerer_spec, ex->descriptor_dim());
      method = eval::MakeSteeredDeDoDeMethod(
          ex, so, st, "DeDoDe " + ModelLabel(f.common) + " + " + st.name + " " + f.steer_mode, mf.options.levels);
    } else if (m == "dedode-lightglue-steered") {
      if (steerer_spec.empty())
        throw std::invalid_argument(
            "--methods dedode-lightglue-steered needs --steerer (this descriptor has no default one)");
      auto ex = MakeExtractor(f.common, nullptr);
      MatchingFlags mf = f.matching;
      mf.matcher = "lightglue";
      auto lightglue = MakeMatcherFromFlags(mf, f.common.descriptor, ex->device(), f.common.download);
      feature::SteeredMatcherOptions estimate;
      estimate.mode = feature::SteerMode::kSubset;
      estimate.subset_size = f.steer_subset > 0 ? f.steer_subset : feature::kLightGlueTurnSubset;
      const feature::Steerer st = feature::MakeSteerer(steerer_spec, ex->descriptor_dim());
      method = eval::MakeSteeredLightGlueDeDoDeMethod(
          ex, std::move(lightglue), estimate, st, "DeDoDe " + MethodLabel(f.common, mf) + " + " + st.name + " turn");
    } else {
      throw std::invalid_argument(
          "--methods takes a comma list of dedode, dedode-lightglue, dedode-steered, dedode-lightglue-steered, sift; "
          "got '" +
          m + "'");
    }
    std::cerr << "running " << method->name() << " on " << pairs.size() << " pairs\n";
    if (!binned) {
      results.push_back(eval::RunHomographyBenchmark(pairs, *method, f.bench));
      if (results.back().stopped) return stop_exit(pairs_of(results.back()));
      continue;
    }
    // Per bin (each pair runs once).
    std::vector<std::vector<eval::HomographyPair>> bins(per_bin.size());
    for (const auto& p : pairs) bins[bin_of(p)].push_back(p);
    for (size_t b = 0; b < bins.size(); ++b) {
      if (bins[b].empty()) continue;
      if (util::StopRequested()) return stop_exit("between methods");
      per_bin[b].push_back(eval::RunHomographyBenchmark(bins[b], *method, f.bench));
      per_bin[b].back().method = method->name();
      if (per_bin[b].back().stopped) return stop_exit(pairs_of(per_bin[b].back()));
    }
  }
  if (binned) {
    // Rows: rotation or zoom bins; columns: MMA@3 / H accuracy@3 per method.
    const size_t t3 = std::find(f.bench.thresholds.begin(), f.bench.thresholds.end(), 3.0) - f.bench.thresholds.begin();
    const size_t t = t3 < f.bench.thresholds.size() ? t3 : 0;
    const std::string px = std::to_string(int(f.bench.thresholds[t]));
    std::ostringstream table;
    table << (f.zoom ? "| zoom (in or out) | pairs" : "| rotation | pairs");
    const size_t first = size_t(std::find_if(per_bin.begin(), per_bin.end(), [](const auto& v) { return !v.empty(); }) -
                                per_bin.begin());
    if (first < per_bin.size())
      for (const auto& r : per_bin[first]) table << " | " << r.method << " MMA@" << px << " / H@" << px;
    table << " |\n|---|---";
    if (first < per_bin.size())
      for (size_t k = 0; k < per_bin[first].size(); ++k) table << "|---";
    table << "|\n" << std::fixed << std::setprecision(3);
    nlohmann::json bins_json = nlohmann::json::array();
    for (size_t b = 0; b < per_bin.size(); ++b) {
      if (per_bin[b].empty()) continue;
      const auto [lo, hi] = bin_range(b);
      if (f.zoom)
        table << "| " << std::setprecision(2) << lo << "-" << hi << "x | " << std::setprecision(3);
      else
        table << "| " << int(lo) << "-" << int(hi) << " deg | ";
      table << per_bin[b][0].corner_errors.size();
      for (const auto& r : per_bin[b]) table << " | " << r.mma[t] << " / " << r.h_accuracy[t];
      table << " |\n";
      bins_json.push_back({{f.zoom ? "from_zoom" : "from_deg", lo},
                           {f.zoom ? "to_zoom" : "to_deg", hi},
                           {"results", nlohmann::json::parse(eval::HomographyResultsJson(per_bin[b], f.bench))}});
    }
    std::cout << table.str();
    if (!f.output.empty())
      WriteText(f.output, nlohmann::json({{f.zoom ? "zoom_bins" : "rotation_bins", bins_json}}).dump(1) + "\n");
    return 0;
  }
  std::cout << eval::FormatHomographyTable(results, f.bench);
  if (!f.output.empty()) WriteText(f.output, eval::HomographyResultsJson(results, f.bench) + "\n");
  return 0;
}

}  // namespace

void RegisterEval(CLI::App& app, Action* run) {
  auto* ev = app.add_subcommand("eval", "Benchmarks: megadepth1500 (relative pose AUC), homography");
  ev->require_subcommand(1);

  auto mf = std::make_shared<MegaDepthFlags>();
  mf->common.extractor.keypoints.num_keypoints = 30000;  // official protocol
  auto* md = ev->add_subcommand("megadepth1500", "MegaDepth-1500 relative pose AUC@5/10/20 (official DeDoDe protocol)");
  md->add_option("--data-root", mf->bench.data_root,
                 "MegaDepth root (image paths in the scene infos are relative to it)");
  md->add_option(
      "--scene-info", mf->scene_info,
      "Folder of LoFTR's 5 MegaDepth-1500 scene-info .npz files (default: --data-root), or one scene-info file");
  md->add_option("--pairs", mf->pairs, "pairs_calibrated.txt (glue-factory format) instead of scene infos");
  md->add_option("--cache-dir", mf->cache_dir, "Per-image feature cache, so an interrupted run resumes ('' = off)")
      ->capture_default_str();
  md->add_option("--max-pairs", mf->bench.max_pairs, "Evaluate only the first N pairs (0 = all)")
      ->capture_default_str();
  md->add_option("--seed", mf->bench.seed, "Seed of the match shuffling")->capture_default_str();
  md->add_option("--ransac-threshold", mf->bench.pose.pixel_threshold, "Essential-matrix inlier threshold in pixels")
      ->capture_default_str();
  md->add_option("--ransac-confidence", mf->bench.pose.confidence, "RANSAC confidence")->capture_default_str();
  md->add_option("--estimator", mf->estimator, "ransac (official) or magsac (OpenCV MAGSAC++)")->capture_default_str();
  md->add_flag("!--no-progress", mf->bench.progress, "No progress bar");
  md->add_option("-o,--output", mf->output, "Write the results (summary + per pair) as JSON");
  AddCommonFlags(*md, mf->common, /*descriptor_default=*/true);
  AddMatchingFlags(*md, mf->matching);
  md->callback([run, mf] { *run = [mf] { return RunMegaDepth(*mf); }; });

  auto hf = std::make_shared<HomographyFlags>();
  auto* ho = ev->add_subcommand("homography", "Homography benchmark: MMA, H accuracy, repeatability (DeDoDe vs SIFT)");
  ho->add_option("--image0", hf->image0, "First image of an explicit pair");
  ho->add_option("--image1", hf->image1, "Second image of an explicit pair");
  ho->add_option("--homography", hf->homography, "3x3 H image0 -> image1 (9 numbers, or OpenCV .xml/.yml)");
  ho->add_option("--pairs-list", hf->pairs_list, "File of lines 'image0 image1 homography' (relative to the file)");
  ho->add_option("--synthetic-from", hf->synthetic_from, "Generate HPatches-like pairs from the photos in this folder");
  ho->add_option("--num-pairs", hf->num_pairs, "Number of generated pairs")->capture_default_str();
  ho->add_option("--seed", hf->seed, "Seed of the generated pairs")->capture_default_str();
  ho->add_option("--methods", hf->methods,
                 "Comma list: dedode (with --matcher), dedode-lightglue (LightGlue whatever --matcher says), "
                 "dedode-steered (dual-softmax with --steerer), dedode-lightglue-steered (the turn estimated with "
                 "--steerer, then LightGlue), sift")
      ->capture_default_str();
  ho->add_flag("--full-rotations", hf->full_rotations,
               "Rotation benchmark: generated pairs (square crops) rotated by 0-360 degrees, results per bin");
  ho->add_option("--rotation-bins", hf->rotation_bins, "Rotation bins of --full-rotations")->capture_default_str();
  ho->add_flag("--zoom", hf->zoom,
               "Scale benchmark: generated pairs zoomed in or out (even odds) by 1 to --max-zoom (log-uniform; "
               "turns within +-10 degrees, corner shifts 5%), results per zoom bin");
  ho->add_option("--max-zoom", hf->max_zoom, "Largest zoom factor of --zoom")->capture_default_str();
  ho->add_option("--zoom-bins", hf->zoom_bins, "Zoom bins of --zoom (equal steps of log zoom)")->capture_default_str();
  ho->add_option("--steerer", hf->steerer,
                 "dedode-steered / dedode-lightglue-steered: C4, SO2[:order] or a steerer file (default: the "
                 "descriptor's)");
  ho->add_option("--steer-subset", hf->steer_subset,
                 "dedode-steered (subset) / dedode-lightglue-steered: keypoints per image for the turn estimate "
                 "(0 = 1000 / 4000)")
      ->capture_default_str();
  ho->add_option("--steer-mode", hf->steer_mode, "dedode-steered: max-sim | max-matches | subset")
      ->capture_default_str();
  ho->add_option("--estimator", hf->estimator, "ransac or magsac")->capture_default_str();
  ho->add_option("--ransac-threshold", hf->bench.estimator.pixel_threshold, "Homography inlier threshold (px)")
      ->capture_default_str();
  ho->add_option("--sift-ratio", hf->sift.ratio, "Lowe's ratio for the SIFT baseline")->capture_default_str();
  ho->add_option("--sift-features", hf->sift.num_features, "SIFT features per image")->capture_default_str();
  ho->add_option("-o,--output", hf->output, "Write the results as JSON");
  AddCommonFlags(*ho, hf->common, /*descriptor_default=*/true);
  AddMatchingFlags(*ho, hf->matching);
  ho->callback([run, hf] { *run = [hf] { return RunHomography(*hf); }; });
}

}  // namespace dedode::exe
