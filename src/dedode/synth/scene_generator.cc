#include "dedode/synth/scene_generator.h"

#include "dedode/synth/sparse_model.h"
#include "dedode/io/colmap_model.h"
#include "dedode/io/prior_detections.h"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <random>
#include <stdexcept>

#include "dedode/io/image_list.h"
#include "dedode/eval/pose_pairs.h"
#include "dedode/geometry/pose.h"
#include "dedode/io/depth_h5.h"
#include "dedode/io/image.h"
#include "dedode/io/pickle_writer.h"

namespace dedode::synth {

void SceneGeneratorOptions::Check() const {
  auto bad = [](const std::string& what) { throw std::invalid_argument("SceneGeneratorOptions: " + what); };
  if (textures_dir.empty()) bad("textures_dir is empty");
  if (scene_name.empty() || scene_name.find('/') != std::string::npos) bad("scene_name must be a plain name");
  if (num_images < 2) bad("num_images must be >= 2, got " + std::to_string(num_images));
  if (width < 16 || height < 16 || width > 8192 || height > 8192)
    bad("image size must be in [16, 8192], got " + std::to_string(width) + "x" + std::to_string(height));
  if (num_boxes < 0 || num_panels < 0) bad("num_boxes and num_panels must be >= 0");
  if (supersample < 1 || supersample > 8) bad("supersample must be in [1, 8], got " + std::to_string(supersample));
  if (!(min_overlap >= 0 && min_overlap <= 1)) bad("min_overlap must be in [0, 1]");
  if (!(focal_min > 0) || !(focal_max >= focal_min)) bad("focal range must satisfy 0 < focal_min <= focal_max");
  if (jpeg_quality < 1 || jpeg_quality > 100) bad("jpeg_quality must be in [1, 100]");
  if (sparse_points_per_image < 0) bad("sparse_points_per_image must be >= 0");
}
namespace {

cv::Mat LoadTexture(const std::string& path) {
  cv::Mat rgb = io::ReadImageRgb(path);
  cv::Mat f;
  rgb.convertTo(f, CV_32FC3, rgb.depth() == CV_16U ? 1.0 / 65535 : 1.0 / 255);
  const double s = 512.0 / std::max(f.cols, f.rows);
  if (s < 1) cv::resize(f, f, cv::Size(), s, s, cv::INTER_AREA);
  return f;
}

// Mirrored repeat so tiles join without seams.
inline double Mirror(double x) {
  const double m = std::fmod(std::abs(x), 2.0);
  return m <= 1 ? m : 2 - m;
}

cv::Vec3f Sample(const cv::Mat& tex, double a, double b) {
  const double x = Mirror(a) * (tex.cols - 1), y = Mirror(b) * (tex.rows - 1);
  const int x0 = std::min(int(x), tex.cols - 2), y0 = std::min(int(y), tex.rows - 2);
  const float fx = float(x - x0), fy = float(y - y0);
  const cv::Vec3f* r0 = tex.ptr<cv::Vec3f>(y0);
  const cv::Vec3f* r1 = tex.ptr<cv::Vec3f>(y0 + 1);
  return (r0[x0] * (1 - fx) + r0[x0 + 1] * fx) * (1 - fy) + (r1[x0] * (1 - fx) + r1[x0 + 1] * fx) * fy;
}

// Nearest hit of the ray C + s d (s > 0). Returns s (or -1) and the colour.
double Trace(const Scene& sc, const cv::Vec3d& C, const cv::Vec3d& d, cv::Vec3f* colour) {
  double best = -1;
  for (const Quad& q : sc.quads) {
    const cv::Vec3d n = q.u.cross(q.v);
    const double denom = d.dot(n);
    if (std::abs(denom) < 1e-12) continue;
    const double s = (q.origin - C).dot(n) / denom;
    if (s <= 1e-6 || (best > 0 && s >= best)) continue;
    const cv::Vec3d P = C + s * d - q.origin;
    const double a = P.dot(q.u) / q.u.dot(q.u), b = P.dot(q.v) / q.v.dot(q.v);
    if (a < 0 || a > 1 || b < 0 || b > 1) continue;
    best = s;
    if (colour)
      *colour = Sample(sc.textures[size_t(q.texture)], a * cv::norm(q.u) / q.tile, b * cv::norm(q.v) / q.tile);
  }
  return best;
}

void AddBox(std::vector<Quad>& quads, const cv::Vec3d& lo, const cv::Vec3d& hi, std::mt19937_64& rng, int ntex) {
  std::uniform_int_distribution<int> tex(0, ntex - 1);
  const cv::Vec3d dx(hi[0] - lo[0], 0, 0), dy(0, hi[1] - lo[1], 0), dz(0, 0, hi[2] - lo[2]);
  const double tile = 1.0;
  quads.push_back({lo, dx, dy, tex(rng), tile});       // front (z = lo)
  quads.push_back({lo + dz, dx, dy, tex(rng), tile});  // back
  quads.push_back({lo, dz, dy, tex(rng), tile});       // left
  quads.push_back({lo + dx, dz, dy, tex(rng), tile});  // right
  quads.push_back({lo, dx, dz, tex(rng), tile});       // top (y = lo, y down)
}

cv::Matx33d LookAt(const cv::Vec3d& C, const cv::Vec3d& target, double roll) {
  cv::Vec3d z = cv::normalize(target - C);
  cv::Vec3d x = cv::normalize(cv::Vec3d(0, 1, 0).cross(z));  // world y is down
  cv::Vec3d y = z.cross(x);
  const double c = std::cos(roll), s = std::sin(roll);
  const cv::Vec3d xr = c * x + s * y, yr = -s * x + c * y;
  return cv::Matx33d(xr[0], xr[1], xr[2], yr[0], yr[1], yr[2], z[0], z[1], z[2]);
}

}  // namespace

Scene MakeScene(const SceneGeneratorOptions& o) {
  if (o.num_images < 2) throw std::invalid_argument("scene generator: need at least 2 images");
  if (o.width < 32 || o.height < 32) throw std::invalid_argument("scene generator: images must be >= 32x32");
  if (o.supersample < 1 || o.supersample > 4) throw std::invalid_argument("scene generator: supersample in [1, 4]");
  const std::vector<std::string> photos = io::ListPhotos(o.textures_dir);
  if (photos.empty()) throw std::runtime_error(o.textures_dir + ": no texture photos (jpg/png) found");
  std::mt19937_64 rng(o.seed);
  std::uniform_real_distribution<double> u(-1, 1), u01(0, 1);
  Scene sc;
  // Up to 12 textures, chosen by the seed.
  std::vector<size_t> idx(photos.size());
  for (size_t i = 0; i < idx.size(); ++i) idx[i] = i;
  std::shuffle(idx.begin(), idx.end(), rng);
  for (size_t i = 0; i < std::min<size_t>(12, idx.size()); ++i) sc.textures.push_back(LoadTexture(photos[idx[i]]));
  const int ntex = int(sc.textures.size());
  std::uniform_int_distribution<int> tex(0, ntex - 1);
  // Room: x in [-5, 5], floor at y = 1.6, walls up to y = -3 (above: sky), back wall z = 10.
  const double X0 = -5, X1 = 5, Yf = 1.6, Yt = -3, Z0 = -3, Z1 = 10;
  sc.quads.push_back({{X0, Yf, Z0}, {X1 - X0, 0, 0}, {0, 0, Z1 - Z0}, tex(rng), 2.5});  // floor
  sc.quads.push_back({{X0, Yt, Z1}, {X1 - X0, 0, 0}, {0, Yf - Yt, 0}, tex(rng), 3.0});  // back wall
  sc.quads.push_back({{X0, Yt, Z0}, {0, 0, Z1 - Z0}, {0, Yf - Yt, 0}, tex(rng), 3.0});  // left wall
  sc.quads.push_back({{X1, Yt, Z0}, {0, 0, Z1 - Z0}, {0, Yf - Yt, 0}, tex(rng), 3.0});  // right wall
  for (int b = 0; b < o.num_boxes; ++b) {
    const double sx = 0.6 + 0.9 * u01(rng), sy = 0.5 + 1.2 * u01(rng), sz = 0.6 + 0.9 * u01(rng);
    const double cx = 3.2 * u(rng), cz = 5.0 + 2.5 * u(rng);
    AddBox(sc.quads, {cx - sx / 2, Yf - sy, cz - sz / 2}, {cx + sx / 2, Yf, cz + sz / 2}, rng, ntex);
  }
  for (int p = 0; p < o.num_panels; ++p) {
    cv::Matx33d R;
    cv::Rodrigues(cv::Vec3d(0.4 * u(rng), 0.8 * u(rng), 0.3 * u(rng)), R);
    const double w = 1.0 + u01(rng), h = 0.8 + u01(rng);
    const cv::Vec3d c(3.0 * u(rng), -0.5 + 0.8 * u(rng), 6.5 + 2 * u(rng));
    const cv::Vec3d eu = R * cv::Vec3d(w, 0, 0), ev = R * cv::Vec3d(0, h, 0);
    sc.quads.push_back({c - eu / 2 - ev / 2, eu, ev, tex(rng), 1.0});
  }
  // Cameras in front of the scene looking roughly at its centre.
  for (int k = 0; k < o.num_images; ++k) {
    View v;
    const double f = o.width * (o.focal_min + (o.focal_max - o.focal_min) * u01(rng));
    v.K =
        cv::Matx33d(f, 0, o.width / 2.0 + 4 * u(rng), 0, f * (1 + 0.01 * u(rng)), o.height / 2.0 + 4 * u(rng), 0, 0, 1);
    const cv::Vec3d C(2.2 * u(rng), -0.2 + 0.4 * u(rng), -0.5 + 1.5 * u(rng));
    const cv::Vec3d target(1.2 * u(rng), 0.4 + 0.4 * u(rng), 6.0 + 1.0 * u(rng));
    v.R = LookAt(C, target, 0.08 * u(rng));
    v.t = -(v.R * C);
    sc.views.push_back(v);
  }
  return sc;
}

void RenderView(const Scene& sc, const View& v, int W, int H, int ss, cv::Mat* rgb, cv::Mat* depth) {
  const cv::Matx33d Kinv = v.K.inv();
  const cv::Matx33d Rt = v.R.t();
  const cv::Vec3d C = -(Rt * v.t);
  cv::Mat colour(H, W, CV_32FC3), z(H, W, CV_32F);
  cv::parallel_for_(cv::Range(0, H), [&](const cv::Range& rows) {
    for (int y = rows.start; y < rows.end; ++y) {
      for (int x = 0; x < W; ++x) {
        // Depth from the pixel centre ray: camera-frame direction with z = 1, so s = z.
        const cv::Vec3d dc = Kinv * cv::Vec3d(x + 0.5, y + 0.5, 1);
        const double s = Trace(sc, C, Rt * dc, nullptr);
        z.at<float>(y, x) = s > 0 ? float(s * dc[2]) : 0.f;
        cv::Vec3f acc(0, 0, 0);
        for (int sy = 0; sy < ss; ++sy)
          for (int sx = 0; sx < ss; ++sx) {
            const cv::Vec3d d = Rt * (Kinv * cv::Vec3d(x + (sx + 0.5) / ss, y + (sy + 0.5) / ss, 1));
            cv::Vec3f c;
            if (Trace(sc, C, d, &c) > 0)
              acc += c;
            else
              acc += cv::Vec3f(0.55f, 0.7f, 0.9f) * float(0.8 + 0.2 * (double(y) / H));  // sky
          }
        colour.at<cv::Vec3f>(y, x) = acc / float(ss * ss);
      }
    }
  });
  colour.convertTo(*rgb, CV_8UC3, 255.0);
  *depth = z;
}

double Covisibility(const View& a, const cv::Mat& da, const View& b, const cv::Mat& db, int step) {
  const cv::Matx33d Kai = a.K.inv();
  cv::Matx33d R;
  cv::Vec3d t;
  geometry::RelativePose(a.R, a.t, b.R, b.t, &R, &t);
  int valid = 0, seen = 0;
  for (int y = step / 2; y < da.rows; y += step)
    for (int x = step / 2; x < da.cols; x += step) {
      const float z = da.at<float>(y, x);
      if (z <= 0) continue;
      ++valid;
      const cv::Vec3d X = R * (Kai * cv::Vec3d(x + 0.5, y + 0.5, 1) * z) + t;
      if (X[2] <= 1e-6) continue;
      const cv::Vec3d p = b.K * X;
      const double u = p[0] / p[2], w = p[1] / p[2];
      if (u < 0 || w < 0 || u >= db.cols || w >= db.rows) continue;
      const float zb = db.at<float>(int(w), int(u));
      if (zb > 0 && std::abs(zb - X[2]) / zb < 0.05) ++seen;
    }
  return valid ? double(seen) / valid : 0;
}

GeneratedScene GenerateScene(const std::string& root, const SceneGeneratorOptions& o) {
  o.Check();
  namespace fs = std::filesystem;
  const Scene sc = MakeScene(o);
  const std::string img_dir = "Undistorted_SfM/" + o.scene_name + "/images";
  const std::string depth_dir = "phoenix/S6/zl548/MegaDepth_v1/" + o.scene_name + "/dense0/depths";
  for (const auto& d : {img_dir, depth_dir, std::string("prep_scene_info"), std::string("scene_info")})
    fs::create_directories(fs::path(root) / d);
  GeneratedScene g;
  g.views = sc.views;
  std::vector<cv::Mat> depths, rgbs;
  for (int k = 0; k < o.num_images; ++k) {
    cv::Mat rgb, depth, bgr;
    RenderView(sc, sc.views[size_t(k)], o.width, o.height, o.supersample, &rgb, &depth);
    const std::string name = o.scene_name + "_" + std::to_string(k);
    g.image_paths.push_back(img_dir + "/" + name + ".jpg");
    g.depth_paths.push_back(depth_dir + "/" + name + ".h5");
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    if (!cv::imwrite((fs::path(root) / g.image_paths.back()).string(), bgr, {cv::IMWRITE_JPEG_QUALITY, o.jpeg_quality}))
      throw std::runtime_error("cannot write " + g.image_paths.back());
    io::WriteDepthH5(depth, (fs::path(root) / g.depth_paths.back()).string());
    depths.push_back(depth);
    rgbs.push_back(rgb);
  }
  for (int i = 0; i < o.num_images; ++i)
    for (int j = i + 1; j < o.num_images; ++j) {
      const double ov =
          std::min(Covisibility(sc.views[size_t(i)], depths[size_t(i)], sc.views[size_t(j)], depths[size_t(j)]),
                   Covisibility(sc.views[size_t(j)], depths[size_t(j)], sc.views[size_t(i)], depths[size_t(i)]));
      if (ov >= o.min_overlap) g.pairs.push_back({i, j, ov});
    }
  // Scene infos (pickles numpy reads) and the pairs text file.
  std::vector<io::PickleValuePtr> paths, dpaths, Ks, Ts, pair_infos;
  std::vector<int64_t> pair_ids;
  std::vector<double> overlaps;
  for (int k = 0; k < o.num_images; ++k) {
    const View& v = sc.views[size_t(k)];
    paths.push_back(io::PickleValue::String(g.image_paths[size_t(k)]));
    dpaths.push_back(io::PickleValue::String(g.depth_paths[size_t(k)]));
    Ks.push_back(io::MakeNumpyF64({3, 3}, std::vector<double>(v.K.val, v.K.val + 9)));
    std::vector<double> T(16, 0.0);
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) T[size_t(4 * r + c)] = v.R(r, c);
      T[size_t(4 * r + 3)] = v.t[r];
    }
    T[15] = 1;
    Ts.push_back(io::MakeNumpyF64({4, 4}, T));
  }
  for (const auto& p : g.pairs) {
    pair_ids.insert(pair_ids.end(), {p.i, p.j});
    overlaps.push_back(p.overlap);
    pair_infos.push_back(io::MakeTuple(
        {io::MakeNumpyI64({2}, {p.i, p.j}), io::MakeNumpyScalarF64(p.overlap), io::MakeNumpyF64({4}, {0, 0, 0, 0})}));
  }
  const auto obj = [](const std::vector<io::PickleValuePtr>& v) { return io::MakeNumpyObjectArray(v); };
  io::WriteNpyObject(*io::MakeDict({{"image_paths", obj(paths)},
                                    {"depth_paths", obj(dpaths)},
                                    {"intrinsics", obj(Ks)},
                                    {"poses", obj(Ts)},
                                    {"pairs", io::MakeNumpyI64({int64_t(g.pairs.size()), 2}, pair_ids)},
                                    {"overlaps", io::MakeNumpyF64({int64_t(g.pairs.size())}, overlaps)}}),
                     (fs::path(root) / "prep_scene_info" / (o.scene_name + ".npy")).string());
  io::WritePickleFile(*io::MakeDict({{"image_paths", obj(paths)},
                                     {"depth_paths", obj(dpaths)},
                                     {"intrinsics", obj(Ks)},
                                     {"poses", obj(Ts)},
                                     {"pair_infos", io::MakeList(pair_infos)}}),
                      (fs::path(root) / "scene_info" / (o.scene_name + ".npz")).string());
  if (o.sparse_points_per_image > 0) {
    std::vector<std::string> names;
    for (const auto& p : g.image_paths) names.push_back(fs::path(p).filename().string());
    const io::ColmapModel model = MakeSparseModel(sc, rgbs, depths, o.sparse_points_per_image, o.seed, names);
    io::WriteColmapModelText(model, (fs::path(root) / "Undistorted_SfM" / o.scene_name / "sparse-txt").string());
    const io::PriorDetections det = io::ComputePriorDetections(model, &names);
    fs::create_directories(fs::path(root) / "prep_scene_info" / "detections");
    io::WriteDetectionsNpy(
        det, (fs::path(root) / "prep_scene_info" / "detections" / ("detections_" + o.scene_name + ".npy")).string());
  }
  for (const auto& p : g.pairs) {
    eval::PosePair e;
    e.image0 = g.image_paths[size_t(p.i)];
    e.image1 = g.image_paths[size_t(p.j)];
    e.K0 = sc.views[size_t(p.i)].K;
    e.K1 = sc.views[size_t(p.j)].K;
    geometry::RelativePose(sc.views[size_t(p.i)].R, sc.views[size_t(p.i)].t, sc.views[size_t(p.j)].R,
                           sc.views[size_t(p.j)].t, &e.R, &e.t);
    e.overlap = p.overlap;
    e.scene = o.scene_name;
    g.pose_pairs.push_back(e);
  }
  return g;
}

}  // namespace dedode::synth
