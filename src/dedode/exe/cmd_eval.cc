#include <ATen/ATen.h>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>

#include "dedode/eval/homography_benchmark.h"
#include "dedode/io/image_list.h"
#include "dedode/eval/pose_benchmark.h"
#include "dedode/exe/common.h"
#include "dedode/exe/commands.h"
#include "dedode/util/weights.h"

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
  return std::filesystem::path(c.detector).stem().string() + " + " +
         std::filesystem::path(c.descriptor).stem().string();
}

struct MegaDepthFlags {
  CommonFlags common;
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
  eval::FeatureCache cache(f.cache_dir, key, ex->options());
  const eval::PoseBenchmarkResult r = eval::RunPoseBenchmark(pairs, *ex, cache, f.bench);
  const std::string method = ModelLabel(f.common);
  std::cout << eval::FormatPoseTable(r, method);
  std::cout << "features: " << r.images_computed << " images computed, " << r.images_cached << " from cache ("
            << (f.cache_dir.empty() ? "disabled" : f.cache_dir) << ")\n";
  if (!f.output.empty()) WriteText(f.output, eval::PoseResultJson(r, method) + "\n");
  return 0;
}

struct HomographyFlags {
  CommonFlags common;
  feature::MatcherOptions matcher;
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
};

int RunHomography(HomographyFlags& f) {
  f.bench.estimator.estimator = ParseEstimator(f.estimator);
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
    auto synth = eval::SyntheticHomographyPairs(io::ListImages(f.synthetic_from), f.num_pairs, f.seed);
    pairs.insert(pairs.end(), synth.begin(), synth.end());
  }
  if (pairs.empty())
    throw std::invalid_argument("no pairs: give --image0/--image1/--homography, --pairs-list or --synthetic-from");
  std::vector<eval::HomographyMethodResult> results;
  std::stringstream ms(f.methods);
  std::string m;
  while (std::getline(ms, m, ',')) {
    std::unique_ptr<eval::HomographyMethod> method;
    if (m == "sift")
      method = eval::MakeSiftMethod(f.sift);
    else if (m == "dedode") {
      auto ex = MakeExtractor(f.common, nullptr);  // resolves --detector / --descriptor auto
      method = eval::MakeDeDoDeMethod(ex, f.matcher, "DeDoDe " + ModelLabel(f.common));
    } else
      throw std::invalid_argument("--methods takes a comma list of dedode, sift; got '" + m + "'");
    std::cerr << "running " << method->name() << " on " << pairs.size() << " pairs\n";
    results.push_back(eval::RunHomographyBenchmark(pairs, *method, f.bench));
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
  AddMatcherFlags(*md, mf->bench.matcher);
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
  ho->add_option("--methods", hf->methods, "Comma list: dedode, sift")->capture_default_str();
  ho->add_option("--estimator", hf->estimator, "ransac or magsac")->capture_default_str();
  ho->add_option("--ransac-threshold", hf->bench.estimator.pixel_threshold, "Homography inlier threshold (px)")
      ->capture_default_str();
  ho->add_option("--sift-ratio", hf->sift.ratio, "Lowe's ratio for the SIFT baseline")->capture_default_str();
  ho->add_option("--sift-features", hf->sift.num_features, "SIFT features per image")->capture_default_str();
  ho->add_option("-o,--output", hf->output, "Write the results as JSON");
  AddCommonFlags(*ho, hf->common, /*descriptor_default=*/true);
  AddMatcherFlags(*ho, hf->matcher);
  ho->callback([run, hf] { *run = [hf] { return RunHomography(*hf); }; });
}

}  // namespace dedode::exe
