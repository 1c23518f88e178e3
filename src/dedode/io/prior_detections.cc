#include "dedode/io/prior_detections.h"

#include <ATen/ATen.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <stdexcept>

#include "dedode/io/npy.h"
#include "dedode/io/numpy_pickle.h"
#include "dedode/io/pickle_writer.h"

namespace dedode::io {
namespace {

using Kind = io::PickleValue::Kind;

std::string Basename(const std::string& name) { return std::filesystem::path(name).filename().string(); }

// A dict with int keys (io::MakeDict only makes str keys); io::Pickle writes any key kind.
io::PickleValuePtr MakeIntKeyDict(std::vector<std::pair<int64_t, io::PickleValuePtr>> items) {
  auto d = io::PickleValue::Make(Kind::kDict);
  d->dict.reserve(items.size());
  for (auto& [k, v] : items) d->dict.emplace_back(io::PickleValue::Int(k), std::move(v));
  return d;
}

io::PickleValuePtr Float32Rows(const std::vector<cv::Vec3f>& rows) {
  static_assert(sizeof(cv::Vec3f) == 12, "cv::Vec3f must be 3 packed floats");
  std::string bytes;
  if (!rows.empty()) bytes.assign(reinterpret_cast<const char*>(rows.data()), rows.size() * sizeof(cv::Vec3f));
  return io::MakeNumpyArray('f', 4, {int64_t(rows.size()), 3}, std::move(bytes));
}

std::string ShapeString(const std::vector<int64_t>& shape) {
  std::string s = "(";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + (shape.size() == 1 ? ",)" : ")");
}

}  // namespace

PriorDetections ComputePriorDetections(const ColmapModel& model, const std::vector<std::string>* order) {
  PriorDetections out;
  // Which model image each index takes.
  std::vector<const ColmapImage*> chosen;
  if (!order) {
    for (const auto& [id, im] : model.images) chosen.push_back(&im);
  } else {
    std::map<std::string, const ColmapImage*> by_base;
    std::map<std::string, const ColmapImage*> clash;  // basename -> a second image with it
    for (const auto& [id, im] : model.images) {
      const std::string b = Basename(im.name);
      auto [it, fresh] = by_base.emplace(b, &im);
      if (!fresh) clash.emplace(b, &im);
    }
    for (const std::string& name : *order) {
      if (name.empty()) {
        chosen.push_back(nullptr);
        continue;
      }
      const std::string b = Basename(name);
      if (auto c = clash.find(b); c != clash.end())
        throw std::runtime_error("prior detections: '" + name + "' is ambiguous: model images " +
                                 std::to_string(by_base[b]->id) + " ('" + by_base[b]->name + "') and " +
                                 std::to_string(c->second->id) + " ('" + c->second->name + "') share its basename");
      auto it = by_base.find(b);
      chosen.push_back(it == by_base.end() ? nullptr : it->second);
      out.num_missing += it == by_base.end();
    }
  }
  // Largest id first, so a hostile id fails before anything large is built.
  for (const auto& [id, p] : model.points3D) out.max_point3D_id = std::max(out.max_point3D_id, id);
  for (const ColmapImage* im : chosen)
    if (im)
      for (const ColmapPoint2D& p : im->points2D) out.max_point3D_id = std::max(out.max_point3D_id, p.point3D_id);
  if (out.max_point3D_id >= kMaxDensePoint3DId)
    throw std::runtime_error("prior detections: point3D_id " + std::to_string(out.max_point3D_id) +
                             " is too large for a dense detections3D array (limit " +
                             std::to_string(kMaxDensePoint3DId - 1) + ")");

  out.detections.resize(chosen.size());
  out.image_ids.assign(chosen.size(), -1);
  out.names.resize(chosen.size());
  for (size_t k = 0; k < chosen.size(); ++k) {
    const ColmapImage* im = chosen[k];
    if (!im) continue;
    out.image_ids[k] = im->id;
    out.names[k] = im->name;
    for (const ColmapPoint2D& p : im->points2D) {
      if (p.point3D_id < 0) continue;  // official: points_np[:, 2] != -1
      out.detections[k].emplace_back(float(p.x), float(p.y), float(p.point3D_id));
      out.num_dangling += !model.points3D.count(p.point3D_id);
    }
  }
  out.points3D.assign(size_t(out.max_point3D_id + 1), cv::Vec3d(0, 0, 0));
  for (const auto& [id, p] : model.points3D) out.points3D[size_t(id)] = p.xyz;
  return out;
}

void WriteDetectionsNpy(const PriorDetections& det, const std::string& path) {
  std::vector<std::pair<int64_t, io::PickleValuePtr>> items;
  items.reserve(det.detections.size());
  for (size_t k = 0; k < det.detections.size(); ++k) items.emplace_back(int64_t(k), Float32Rows(det.detections[k]));
  io::WriteNpyObject(*MakeIntKeyDict(std::move(items)), path);
}

void WriteDetections3DNpy(const PriorDetections& det, const std::string& path) {
  static_assert(sizeof(cv::Vec3d) == 24, "cv::Vec3d must be 3 packed doubles");
  const int64_t n = int64_t(det.points3D.size());
  const at::Tensor t =
      n ? at::from_blob(const_cast<double*>(det.points3D[0].val), {n, 3}, at::kDouble) : at::zeros({0, 3}, at::kDouble);
  io::WriteNpy(t, path);
}

std::vector<std::vector<cv::Vec3f>> LoadDetectionsNpy(const std::string& path) {
  const io::PickleValuePtr v = io::LoadNumpyPickle(path);
  if (v->kind != Kind::kDict)
    throw std::runtime_error(path + ": expected a dict {image index: (n, 3) array} (np.save of a dict), got " +
                             v->Describe());
  int64_t max_key = -1;
  for (const auto& [k, a] : v->dict) {
    if (k->kind != Kind::kInt) throw std::runtime_error(path + ": key " + k->Describe() + " is not an int image index");
    if (k->i < 0 || k->i >= kMaxDetectionsIndex)
      throw std::runtime_error(path + ": key " + std::to_string(k->i) + " is outside [0, " +
                               std::to_string(kMaxDetectionsIndex) + ")");
    max_key = std::max(max_key, k->i);
  }
  std::vector<std::vector<cv::Vec3f>> out(size_t(max_key + 1));
  for (const auto& [k, val] : v->dict) {
    const std::string what = path + ": key " + std::to_string(k->i);
    const io::NumpyArray* a = io::NumpyOf(*val);
    if (!a || val->type != "numpy.ndarray" || (a->kind != 'f' && a->kind != 'i' && a->kind != 'u'))
      throw std::runtime_error(what + ": expected a numeric (n, 3) array, got " +
                               (a ? "a numpy " + std::string(1, a->kind) + std::to_string(a->itemsize) + " " +
                                        (val->type == "numpy.scalar" ? "scalar" : "array")
                                  : val->Describe()));
    const bool empty_1d = a->shape.size() == 1 && a->shape[0] == 0;
    if (!empty_1d && (a->shape.size() != 2 || (a->shape[1] != 3 && a->shape[1] != 2)))
      throw std::runtime_error(what + ": expected shape (n, 3) or (n, 2), got " + ShapeString(a->shape));
    if (empty_1d) continue;
    const int64_t n = a->shape[0], c = a->shape[1];
    std::vector<cv::Vec3f>& rows = out[size_t(k->i)];
    rows.resize(size_t(n));
    for (int64_t r = 0; r < n; ++r)
      rows[size_t(r)] =
          cv::Vec3f(float(a->at(r * c)), float(a->at(r * c + 1)), c == 3 ? float(a->at(r * c + 2)) : -1.f);
  }
  return out;
}

std::vector<std::string> ReadSceneInfoImagePaths(const std::string& path) {
  const io::PickleValuePtr v = io::LoadNumpyPickle(path);
  if (v->kind != Kind::kDict) throw std::runtime_error(path + ": expected a scene-info dict, got " + v->Describe());
  const io::PickleValuePtr paths = v->Get("image_paths");
  if (!paths) throw std::runtime_error(path + ": scene info has no 'image_paths'");
  const io::NumpyArray* a = io::NumpyOf(*paths);
  const bool object_array = a && a->kind == 'O' && a->shape.size() == 1;
  if (!object_array && paths->kind != Kind::kList && paths->kind != Kind::kTuple)
    throw std::runtime_error(
        path + ": 'image_paths' must be a 1-D object array or a list, got " +
        (a ? "a numpy " + std::string(1, a->kind) + " array of shape " + ShapeString(a->shape) : paths->Describe()));
  std::vector<std::string> out;
  out.reserve(paths->items.size());
  for (size_t i = 0; i < paths->items.size(); ++i) {
    const io::PickleValue& p = *paths->items[i];
    if (p.kind == Kind::kString)
      out.push_back(p.s);
    else if (p.kind == Kind::kNone)
      out.emplace_back();
    else
      throw std::runtime_error(path + ": image_paths[" + std::to_string(i) + "]: expected str or None, got " +
                               p.Describe());
  }
  return out;
}

}  // namespace dedode::io
