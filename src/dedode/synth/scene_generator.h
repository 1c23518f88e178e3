// Synthetic piecewise-planar scenes with exact depth, for tests, benchmarks and training
// without MegaDepth. A room (floor, walls, optional ceiling gap = sky) with random boxes
// and tilted panels, every face textured with a real photo, rendered by ray casting from
// several cameras. Output uses MegaDepth's on-disk layout:
//   Undistorted_SfM/<scene>/images/<scene>_<k>.jpg
//   phoenix/S6/zl548/MegaDepth_v1/<scene>/dense0/depths/<scene>_<k>.h5   (dataset "depth")
//   prep_scene_info/<scene>.npy   DKM/DeDoDe training scene info (pickled dict)
//   scene_info/<scene>.npz        LoFTR-style test scene info (pickled dict)
//   Undistorted_SfM/<scene>/sparse-txt/  COLMAP text model (synth/sparse_model.h), and from it
//   prep_scene_info/detections/detections_<scene>.npy  prior detections for training
// and returns the pairs with relative poses (for pairs_calibrated.txt, written by the CLI).
// Cameras follow OpenCV conventions (x right, y down, z forward); poses are world-to-camera
// [R | t] (x_cam = R X + t), depth is z in the camera frame, 0 where a ray hits nothing.
// Everything is deterministic for a given seed and texture folder.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "dedode/eval/pose_pairs.h"

namespace dedode::synth {

struct SceneGeneratorOptions {
  std::string textures_dir;                 // folder of photos used as textures (recursive)
  std::string scene_name = "synth0000";     // scene id used in file names
  int num_images = 8;                       // cameras
  int width = 640, height = 480;            // image size
  int num_boxes = 4;                        // boxes on the floor
  int num_panels = 2;                       // tilted textured panels
  int supersample = 2;                      // colour samples per pixel per axis (antialiasing)
  double min_overlap = 0.1;                 // keep pairs whose covisibility is at least this
  double focal_min = 0.8, focal_max = 1.2;  // focal length range, in image widths
  uint64_t seed = 0;                        // everything random derives from this
  int jpeg_quality = 95;                    // quality of the written JPEGs
  int sparse_points_per_image = 400;        // SfM-like points seeded per image (0 = no sparse model)
  void Check() const;                       // throws std::invalid_argument naming the bad option
};

struct Quad {
  cv::Vec3d origin, u, v;  // corner and the two edge vectors
  int texture = 0;         // index into the texture list
  double tile = 2.0;       // metres per texture repeat
};

struct View {
  cv::Matx33d K;
  cv::Matx33d R;  // world -> camera
  cv::Vec3d t;
};

struct PairInfo {
  int i = 0, j = 0;
  double overlap = 0;  // min of the two directional covisibility shares
};

struct Scene {
  std::vector<Quad> quads;
  std::vector<cv::Mat> textures;  // CV_32FC3 RGB in [0, 1]
  std::vector<View> views;
};

// Random scene and cameras (no rendering).
Scene MakeScene(const SceneGeneratorOptions& options);

// Renders view `v` of `scene`: RGB 8-bit image and CV_32F z-depth (0 = no surface).
void RenderView(const Scene& scene, const View& v, int width, int height, int supersample, cv::Mat* rgb,
                cv::Mat* depth);

// Covisibility of view a in view b: share of a's valid-depth pixels (sampled every
// `step` px) that project inside b with consistent depth (relative error < 0.05).
double Covisibility(const View& a, const cv::Mat& depth_a, const View& b, const cv::Mat& depth_b, int step = 8);

struct GeneratedScene {
  std::vector<std::string> image_paths, depth_paths;  // relative to the output root
  std::vector<View> views;
  std::vector<PairInfo> pairs;
  std::vector<eval::PosePair> pose_pairs;  // same pairs with K and relative pose
};

// Generates, renders and writes one scene under `out_root` (layout above).
GeneratedScene GenerateScene(const std::string& out_root, const SceneGeneratorOptions& options);

}  // namespace dedode::synth
