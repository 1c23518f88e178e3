#include <filesystem>
#include <iostream>
#include <memory>

#include "dedode/exe/commands.h"
#include "dedode/io/colmap_model.h"
#include "dedode/io/prior_detections.h"

namespace dedode::exe {
namespace {

struct PrepDetectionsFlags {
  std::string model;       // --model: COLMAP sparse model folder (binary or text)
  std::string scene_info;  // --scene-info: prep_scene_info/<scene>.npy whose image_paths give the index order
  std::string output;      // --output: detections_<scene>.npy
  std::string output_3d;   // --output-3d: detections3D_<scene>.npy (optional)
};

void CreateParent(const std::string& path) {
  const std::filesystem::path parent = std::filesystem::path(path).parent_path();
  if (!parent.empty()) std::filesystem::create_directories(parent);
}

int RunPrepDetections(const PrepDetectionsFlags& f) {
  const io::ColmapModel model = io::ReadColmapModel(f.model);
  std::vector<std::string> names;
  if (!f.scene_info.empty()) names = io::ReadSceneInfoImagePaths(f.scene_info);
  const io::PriorDetections d = io::ComputePriorDetections(model, f.scene_info.empty() ? nullptr : &names);
  size_t total = 0, empty = 0;
  for (const auto& rows : d.detections) {
    total += rows.size();
    empty += rows.empty();
  }
  std::cout << f.model << ": " << model.cameras.size() << " cameras, " << model.images.size() << " images, "
            << model.points3D.size() << " points3D\n";
  if (!f.scene_info.empty())
    std::cout << f.scene_info << ": " << names.size() << " image paths, " << d.num_missing
              << " of them not in the model (empty detections)\n";
  if (d.num_dangling)
    std::cerr << "warning: " << d.num_dangling << " 2-D points refer to point3D ids missing from points3D (kept, "
              << "as the official prep_keypoints.py does; their detections3D rows are zeros)\n";
  if (d.max_point3D_id >= (int64_t(1) << 24))
    std::cerr << "warning: point3D ids up to " << d.max_point3D_id
              << " are not exact in float32 (above 2^24), as in the official files\n";
  CreateParent(f.output);
  io::WriteDetectionsNpy(d, f.output);
  std::cout << "wrote " << d.detections.size() << " images (" << empty << " empty), " << total << " detections to "
            << f.output << "\n";
  if (!f.output_3d.empty()) {
    CreateParent(f.output_3d);
    io::WriteDetections3DNpy(d, f.output_3d);
    std::cout << "wrote float64 (" << d.points3D.size() << ", 3) point positions to " << f.output_3d << "\n";
  }
  return 0;
}

}  // namespace

void RegisterPrepDetections(CLI::App& app, Action* run) {
  auto f = std::make_shared<PrepDetectionsFlags>();
  auto* sub = app.add_subcommand(
      "prep-detections",
      "Prior detections for detector training from a COLMAP model (as DeDoDe's data_prep/prep_keypoints.py)");
  sub->add_option("--model", f->model, "COLMAP sparse model folder (cameras/images/points3D .bin or .txt)")->required();
  sub->add_option("--scene-info", f->scene_info,
                  "prep_scene_info/<scene>.npy: order images by its image_paths (default: images.txt order)")
      ->capture_default_str();
  sub->add_option("-o,--output", f->output,
                  "detections_<scene>.npy: dict {image index: float32 (n, 3) x, y, point3D_id}")
      ->required();
  sub->add_option("--output-3d", f->output_3d, "detections3D_<scene>.npy: float64 (max point3D_id + 1, 3) xyz")
      ->capture_default_str();
  sub->callback([run, f] { *run = [f] { return RunPrepDetections(*f); }; });
}

}  // namespace dedode::exe
