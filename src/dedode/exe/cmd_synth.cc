#include <filesystem>
#include <iostream>
#include <memory>

#include "dedode/exe/common.h"
#include "dedode/exe/commands.h"
#include "dedode/synth/scene_generator.h"

namespace dedode::exe {
namespace {

struct SynthFlags {
  synth::SceneGeneratorOptions scene;
  std::string out;
  std::string size = "640x480";
  int num_scenes = 1;
};

int RunSynth(SynthFlags& f) {
  if (f.out.empty()) throw std::invalid_argument("--out is required");
  if (f.scene.textures_dir.empty()) throw std::invalid_argument("--textures is required");
  if (f.num_scenes < 1) throw std::invalid_argument("--num-scenes must be >= 1");
  ParseSize(f.size, &f.scene.width, &f.scene.height);
  std::vector<eval::PosePair> all;
  const uint64_t seed = f.scene.seed;
  for (int s = 0; s < f.num_scenes; ++s) {
    synth::SceneGeneratorOptions o = f.scene;
    o.seed = seed + uint64_t(s);
    char name[32];
    std::snprintf(name, sizeof name, "synth%04d", int(o.seed % 10000));
    o.scene_name = name;
    const synth::GeneratedScene g = synth::GenerateScene(f.out, o);
    std::cout << o.scene_name << ": " << g.image_paths.size() << " images, " << g.pairs.size()
              << " pairs with overlap >= " << o.min_overlap << "\n";
    all.insert(all.end(), g.pose_pairs.begin(), g.pose_pairs.end());
  }
  const std::string pairs = (std::filesystem::path(f.out) / "pairs_calibrated.txt").string();
  eval::WritePairsCalibrated(all, pairs);
  std::cout << "wrote " << all.size() << " pairs to " << pairs << "\n";
  return 0;
}

}  // namespace

void RegisterSynth(CLI::App& app, Action* run) {
  auto f = std::make_shared<SynthFlags>();
  auto* sub =
      app.add_subcommand("synth", "Generate synthetic piecewise-planar scenes in MegaDepth's layout (exact depth)");
  sub->add_option("--out", f->out, "Output root (MegaDepth layout + scene infos + pairs_calibrated.txt)");
  sub->add_option("--textures", f->scene.textures_dir, "Folder of photos used as textures");
  sub->add_option("--num-scenes", f->num_scenes, "Scenes to generate (seeds seed, seed+1, ...)")->capture_default_str();
  sub->add_option("--num-images", f->scene.num_images, "Cameras per scene")->capture_default_str();
  sub->add_option("--size", f->size, "Image size WxH")->capture_default_str();
  sub->add_option("--boxes", f->scene.num_boxes, "Boxes per scene")->capture_default_str();
  sub->add_option("--panels", f->scene.num_panels, "Tilted panels per scene")->capture_default_str();
  sub->add_option("--supersample", f->scene.supersample, "Colour samples per pixel per axis")->capture_default_str();
  sub->add_option("--min-overlap", f->scene.min_overlap, "Minimum pair covisibility")->capture_default_str();
  sub->add_option("--seed", f->scene.seed, "Seed of the first scene")->capture_default_str();
  sub->callback([run, f] { *run = [f] { return RunSynth(*f); }; });
}

}  // namespace dedode::exe
