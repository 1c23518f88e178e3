#include "dedode/interop/colmap_import.h"

#include <ATen/ATen.h>

#include <algorithm>
#include <filesystem>
#include <optional>
#include <map>
#include <stdexcept>

#include "dedode/interop/colmap_database.h"
#include "dedode/interop/exif_focal.h"
#include "dedode/interop/features_h5.h"
#include "dedode/interop/matches_h5.h"
#include "dedode/io/colmap_model.h"
#include "dedode/util/atomic_file.h"
#include "dedode/util/interrupt.h"

namespace dedode::interop {
namespace fs = std::filesystem;

namespace {

// COLMAP's parameter vector of `model` for focal f and principal point (cx, cy).
std::vector<double> CameraParams(const std::string& model, double f, double cx, double cy) {
  if (model == "SIMPLE_PINHOLE") return {f, cx, cy};
  if (model == "PINHOLE") return {f, f, cx, cy};
  if (model == "SIMPLE_RADIAL") return {f, cx, cy, 0};
  if (model == "RADIAL") return {f, cx, cy, 0, 0};
  if (model == "OPENCV") return {f, f, cx, cy, 0, 0, 0, 0};
  throw std::invalid_argument("colmap: camera model '" + model +
                              "' is not one of SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV");
}

}  // namespace

void ColmapImportOptions::Check() const {
  CameraParams(camera_model, 1, 0, 0);
  if (!(default_focal_factor > 0 && default_focal_factor < 100))
    throw std::invalid_argument("colmap: --default-focal-factor must be in (0, 100)");
}

ColmapImportReport ImportToColmap(const std::string& images_dir, const std::string& features_path,
                                  const std::string& matches_path, const std::vector<ImagePair>& given_pairs,
                                  const std::string& database, const ColmapImportOptions& o) {
  o.Check();
  if (fs::exists(database) && !o.overwrite)
    throw std::runtime_error(database + ": database exists (use --overwrite to replace it)");
  const io::H5File features(features_path, io::H5File::Mode::kRead);
  const io::H5File matches(matches_path, io::H5File::Mode::kRead);
  const std::vector<std::string> names = ListFeatureNames(features);
  if (names.empty()) throw std::runtime_error(features_path + ": no images");

  std::vector<ImagePair> pairs = given_pairs;
  if (pairs.empty()) {
    std::map<std::string, std::string> by_key;  // name with '/' -> '-' => name
    for (const std::string& n : names) {
      std::string k = n;
      std::replace(k.begin(), k.end(), '/', '-');
      const auto [it, fresh] = by_key.emplace(k, n);
      if (!fresh)
        throw std::runtime_error(features_path + ": images '" + it->second + "' and '" + n +
                                 "' have the same hloc pair key; pass the pairs file (--pairs)");
    }
    for (const std::string& g : matches.LeafGroups()) {
      const size_t slash = g.find('/');
      const auto a = by_key.find(g.substr(0, slash)),
                 b = by_key.find(slash == std::string::npos ? "" : g.substr(slash + 1));
      if (slash == std::string::npos || a == by_key.end() || b == by_key.end())
        throw std::runtime_error(matches_path + ": pair '" + g + "' does not name two images of " + features_path);
      pairs.emplace_back(a->second, b->second);
    }
  } else {
    CheckPairKeysDistinct(pairs, "colmap");
  }

  const std::string tmp = util::TemporaryPathFor(database);
  const auto discard = [&] {
    std::error_code ec;
    fs::remove(tmp, ec);
  };
  ColmapImportReport report;
  try {
    ColmapDatabase db(tmp, /*overwrite=*/true);
    db.BeginTransaction();
    const int model_id = io::FindColmapCameraModel(o.camera_model)->id;
    std::map<std::string, int64_t> image_ids;
    std::map<std::string, int64_t> num_keypoints;
    int64_t shared_camera = -1, shared_w = 0, shared_h = 0;
    std::map<std::string, const io::ColmapCamera*> known;
    io::ColmapModel known_model;
    if (!o.known_cameras.empty()) {
      known_model = io::ReadColmapModel(o.known_cameras);
      for (const auto& [id, im] : known_model.images) {
        const auto c = known_model.cameras.find(im.camera_id);
        if (c == known_model.cameras.end())
          throw std::runtime_error(o.known_cameras + ": image '" + im.name + "' has no camera " +
                                   std::to_string(im.camera_id));
        known[im.name] = &c->second;
      }
    }
    for (const std::string& n : names) {
      if (util::StopRequested()) break;
      const feature::ImageFeatures f = ReadFeatures(features, n);
      if (const auto k = known.find(n); k != known.end()) {
        const io::ColmapCamera& c = *k->second;
        if (c.width != f.width || c.height != f.height)
          throw std::runtime_error(o.known_cameras + ": camera of '" + n + "' is " + std::to_string(c.width) + "x" +
                                   std::to_string(c.height) + ", the image " + std::to_string(f.width) + "x" +
                                   std::to_string(f.height));
        const int64_t id = db.AddImage(n, db.AddCamera(io::FindColmapCameraModel(c.model)->id, c.width, c.height,
                                                       c.params, /*prior_focal_length=*/true));
        ++report.cameras;
        ++report.known_cameras;
        db.AddKeypoints(id, f.keypoints);
        image_ids[n] = id;
        num_keypoints[n] = f.keypoints.size(0);
        ++report.images;
        continue;
      }
      std::optional<double> focal;
      if (!images_dir.empty())
        if (const auto exif = ReadExifFocal((fs::path(images_dir) / n).string()))
          focal = FocalLengthPixels(*exif, f.width, f.height);
      int64_t camera = shared_camera;
      if (o.single_camera && camera >= 0 && (f.width != shared_w || f.height != shared_h))
        throw std::runtime_error("colmap: --single-camera, but '" + n + "' is " + std::to_string(f.width) + "x" +
                                 std::to_string(f.height) + " and the first image " + std::to_string(shared_w) + "x" +
                                 std::to_string(shared_h));
      if (!o.single_camera || camera < 0) {
        const double fpx = focal ? *focal : o.default_focal_factor * std::max(f.width, f.height);
        camera = db.AddCamera(model_id, f.width, f.height,
                              CameraParams(o.camera_model, fpx, f.width / 2.0, f.height / 2.0), focal.has_value());
        ++report.cameras;
        shared_camera = camera;
        shared_w = f.width;
        shared_h = f.height;
      }
      if (focal) ++report.exif_focals;
      const int64_t id = db.AddImage(n, camera);
      db.AddKeypoints(id, f.keypoints);
      image_ids[n] = id;
      num_keypoints[n] = f.keypoints.size(0);
      ++report.images;
    }
    std::map<int64_t, std::string> written;  // pair_id -> pair, for repeated pairs
    for (const auto& [a, b] : pairs) {
      if (util::StopRequested()) break;
      const auto ia = image_ids.find(a), ib = image_ids.find(b);
      if (ia == image_ids.end() || ib == image_ids.end())
        throw std::runtime_error("colmap: pair (" + a + ", " + b + "): " + (ia == image_ids.end() ? a : b) +
                                 " is not in " + features_path);
      if (!written.emplace(ColmapDatabase::PairId(ia->second, ib->second), a + " " + b).second) continue;
      const PairMatchesRead m = ReadPairMatches(matches, a, b);
      if (!m.found) throw std::runtime_error(matches_path + ": no matches for the pair (" + a + ", " + b + ")");
      // matches0 has one entry per keypoint of its first image: another length means the
      // matches are of other features (features.h5 extracted again, matches.h5 kept).
      const std::string& first = m.reversed ? b : a;
      if (m.rows != num_keypoints[first])
        throw std::runtime_error(matches_path + ": pair (" + a + ", " + b + "): matches0 has " +
                                 std::to_string(m.rows) + " entries but '" + first + "' has " +
                                 std::to_string(num_keypoints[first]) + " keypoints in " + features_path +
                                 ": the matches are of other features (match again into a new matches.h5)");
      if (m.indices.size(0) > 0 && (m.indices.select(1, 0).max().item<int64_t>() >= num_keypoints[a] ||
                                    m.indices.select(1, 1).max().item<int64_t>() >= num_keypoints[b]))
        throw std::runtime_error(matches_path + ": pair (" + a + ", " + b +
                                 ") has match indices beyond the keypoints of " + features_path);
      db.AddMatches(ia->second, ib->second, m.indices);
      ++report.pairs;
      report.matches += m.indices.size(0);
    }
    if (util::StopRequested()) {
      report.stopped = true;  // the database is not complete: not committed, removed below
    } else {
      db.CommitTransaction();
    }
  } catch (...) {
    discard();
    throw;
  }
  if (report.stopped) {
    discard();
    return report;
  }
  util::CommitFile(tmp, database);
  return report;
}

}  // namespace dedode::interop
