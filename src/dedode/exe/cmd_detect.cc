#include <ATen/ATen.h>
#include <nlohmann/json.hpp>

#include <iostream>
#include <memory>
#include <utility>
#include <vector>

#include "dedode/exe/common.h"
#include "dedode/feature/draw_matches.h"
#include "dedode/feature/draw_score_map.h"
#include "dedode/exe/commands.h"
#include "dedode/io/npy.h"
#include "dedode/models/weights.h"

namespace dedode::exe {
namespace {

struct DetectFlags {
  CommonFlags common;
  std::string image;             // positional
  std::string output;            // -o: .json or .npy
  std::string descriptions_out;  // --descriptions-out: .npy
  std::string score_map_out;     // --score-map-out: .npy (H x W) or a picture (heat map over the photo)
  std::string grid_out;          // --grid-out: .npy (D x H x W description grid)
  feature::ScoreMapVizOptions score_map_viz;
};

// JSON document with keypoints (original pixels), scores and sizes.
nlohmann::json FeaturesJson(const std::string& image, const feature::ImageFeatures& f,
                            const feature::ExtractorOptions& o) {
  nlohmann::json j;
  j["image"] = image;
  j["width"] = f.width;
  j["height"] = f.height;
  const cv::Size s = io::InferenceSize(f.width, f.height, o.size);
  j["inference_size"] = {s.width, s.height};
  j["convention"] = "pixel coordinates (x, y) of the original image; pixel i spans [i, i+1), centre i+0.5";
  j["num_keypoints"] = f.keypoints.size(0);
  auto kp = f.keypoints.accessor<float, 2>();
  auto sc = f.scores.accessor<float, 1>();
  nlohmann::json pts = nlohmann::json::array(), scores = nlohmann::json::array();
  for (int64_t i = 0; i < kp.size(0); ++i) {
    pts.push_back({kp[i][0], kp[i][1]});
    scores.push_back(sc[i]);
  }
  j["keypoints"] = std::move(pts);
  j["scores"] = std::move(scores);
  if (f.keypoint_scales.defined()) {  // --scales: the pyramid level of each row
    const at::Tensor ks = f.keypoint_scales.contiguous();
    j["keypoint_scales"] = std::vector<float>(ks.data_ptr<float>(), ks.data_ptr<float>() + ks.numel());
  }
  return j;
}

int RunDetect(DetectFlags& f) {
  const feature::ExtractorOptions opts = Finalize(f.common);
  if (!f.descriptions_out.empty() && f.common.descriptor.empty())
    throw std::invalid_argument("--descriptions-out needs --descriptor");
  const std::string ext = Extension(f.output);
  if (!f.output.empty() && ext != ".json" && ext != ".npy")
    throw std::invalid_argument("-o must end in .json or .npy, got '" + f.output + "'");
  if (!f.grid_out.empty() && f.common.descriptor.empty()) throw std::invalid_argument("--grid-out needs --descriptor");
  if (!f.grid_out.empty() && Extension(f.grid_out) != ".npy")
    throw std::invalid_argument("--grid-out must end in .npy, got '" + f.grid_out + "'");
  const std::string map_ext = Extension(f.score_map_out);
  const bool map_npy = map_ext == ".npy";
  if (!f.score_map_out.empty() && !map_npy && map_ext != ".png" && map_ext != ".jpg" && map_ext != ".jpeg")
    throw std::invalid_argument("--score-map-out must end in .npy, .png or .jpg, got '" + f.score_map_out + "'");
  f.score_map_viz.Check();
  auto detector = LoadDetectorFromFlags(f.common);
  std::optional<models::DeDoDeDescriptor> descriptor;
  if (!f.common.descriptor.empty()) descriptor = LoadDescriptorFromFlags(f.common);
  feature::Extractor ex(std::move(detector), std::move(descriptor), opts);  // moved: the engine keeps the only weights
  feature::ExtractionProfile prof;
  const io::PreparedImage image = io::PrepareImage(f.image, opts.size);
  // The dense outputs come from the same pass at a single scale; with --scales the networks
  // run once more, at scale 1, for them.
  const bool want_dense = !f.score_map_out.empty() || !f.grid_out.empty();
  const feature::DenseOptions dense_options{!f.score_map_out.empty(), !f.grid_out.empty()};
  const bool one_pass = want_dense && feature::IsSingleScale(opts.scales);
  feature::DenseFeatures dense;
  const feature::ImageFeatures feats =
      one_pass ? ex.ExtractWithDense(image, dense_options, &dense, &prof) : ex.Extract(image, &prof);
  std::cout << "engine: " << ex.EngineSummary() << "\n";
  std::cout << f.image << ": " << feats.keypoints.size(0) << " keypoints (" << feats.width << "x" << feats.height
            << "), detect " << prof.detect_ms << " ms";
  if (ex.has_descriptor()) std::cout << ", describe " << prof.describe_ms << " ms";
  std::cout << "\n";
  if (ext == ".json") {
    WriteText(f.output, FeaturesJson(f.image, feats, opts).dump() + "\n");
  } else if (ext == ".npy") {
    std::vector<at::Tensor> cols{feats.keypoints, feats.scores.unsqueeze(1)};
    if (feats.keypoint_scales.defined()) cols.push_back(feats.keypoint_scales.unsqueeze(1));  // --scales: the level
    io::WriteNpy(at::cat(cols, 1), f.output);
  }
  if (!f.descriptions_out.empty()) io::WriteNpy(feats.descriptions, f.descriptions_out);
  if (want_dense) {
    if (!one_pass) dense = ex.Dense(image, dense_options);
    if (map_npy)
      io::WriteNpy(dense.score_map, f.score_map_out);
    else if (!f.score_map_out.empty())
      feature::WriteImage(f.score_map_out, feature::DrawScoreMap(dense.score_map, image.rgb, f.score_map_viz));
    if (!f.grid_out.empty()) io::WriteNpy(dense.descriptions, f.grid_out);
  }
  return 0;
}

}  // namespace

void RegisterDetect(CLI::App& app, Action* run) {
  auto f = std::make_shared<DetectFlags>();
  auto* sub = app.add_subcommand("detect", "Detect keypoints (and optionally describe them) in one image");
  sub->add_option("image", f->image, "Image file (JPEG, PNG, ...)")->required();
  AddCommonFlags(*sub, f->common, /*descriptor_default=*/false);
  sub->add_option("-o,--output", f->output,
                  "Output: .json (keypoints, scores, sizes) or .npy (float32 K x 3: x, y, score; K x 4 with the "
                  "pyramid level's scale under --scales)");
  sub->add_option("--descriptions-out", f->descriptions_out, "Write descriptions (float32 K x D) to this .npy");
  sub->add_option("--score-map-out", f->score_map_out,
                  "Write the detector's dense score map (softmax of the logits, at the inference size): .npy "
                  "(float32 H x W) or .png / .jpg (a heat map over the photo)");
  sub->add_option("--score-map-decades", f->score_map_viz.decades,
                  "Heat map colour range: decades of score below the maximum")
      ->capture_default_str();
  sub->add_option("--score-map-opacity", f->score_map_viz.opacity, "Heat map opacity over the photo, in (0, 1]")
      ->capture_default_str();
  sub->add_option("--grid-out", f->grid_out,
                  "Write the descriptor's dense description grid (float32 D x H x W at the inference size; 630 MB "
                  "for B at 784x784) to this .npy; at a single scale, --descriptions-out's rows are then sampled from "
                  "it (within ~1e-4 of those without it)");
  sub->callback([run, f] { *run = [f] { return RunDetect(*f); }; });
}

}  // namespace dedode::exe
