#include "dedode/eval/pose_pairs.h"

#include <fstream>
#include <iomanip>
#include <sstream>
#include <stdexcept>

#include "dedode/geometry/pose.h"
#include "dedode/io/numpy_pickle.h"
#include "dedode/util/atomic_file.h"

namespace dedode::eval {
namespace {

using Kind = io::PickleValue::Kind;

}  // namespace

std::vector<PosePair> ReadLoftrSceneInfo(const std::string& path) {
  io::PickleValuePtr root = io::LoadNumpyPickle(path);
  if (root->kind != Kind::kDict) throw std::runtime_error(path + ": scene info is not a dict");
  const auto& images = io::ObjectElements(io::RequireField(*root, "image_paths", path), path + ": image_paths");
  const auto& Ks = io::ObjectElements(io::RequireField(*root, "intrinsics", path), path + ": intrinsics");
  const auto& poses = io::ObjectElements(io::RequireField(*root, "poses", path), path + ": poses");
  const auto& pairs = io::ObjectElements(io::RequireField(*root, "pair_infos", path), path + ": pair_infos");
  if (Ks.size() != images.size() || poses.size() != images.size())
    throw std::runtime_error(path + ": image_paths, intrinsics and poses differ in length");
  std::string scene = path.substr(path.find_last_of('/') + 1);
  std::vector<PosePair> out;
  for (size_t p = 0; p < pairs.size(); ++p) {
    const std::string what = path + ": pair_infos[" + std::to_string(p) + "]";
    const io::PickleValue& info = *pairs[p];
    if (info.kind != Kind::kTuple || info.items.empty()) throw std::runtime_error(what + " is not a tuple");
    const std::vector<double> ij = io::ToDoubles(*info.items[0], what);
    if (ij.size() != 2) throw std::runtime_error(what + ": expected an index pair");
    const int64_t i = int64_t(ij[0]), j = int64_t(ij[1]);
    if (i < 0 || j < 0 || size_t(i) >= images.size() || size_t(j) >= images.size())
      throw std::runtime_error(what + ": image index out of range");
    for (int64_t k : {i, j})
      if (images[k]->kind != Kind::kString)
        throw std::runtime_error(what + ": image " + std::to_string(k) + " has no path");
    PosePair pp;
    pp.scene = scene;
    pp.image0 = images[i]->s;
    pp.image1 = images[j]->s;
    pp.K0 = io::ToMatx33(*Ks[i], what + " K0");
    pp.K1 = io::ToMatx33(*Ks[j], what + " K1");
    const cv::Matx44d T0 = io::ToMatx44(*poses[i], what + " T0"), T1 = io::ToMatx44(*poses[j], what + " T1");
    geometry::RelativePose(T0.get_minor<3, 3>(0, 0), cv::Vec3d(T0(0, 3), T0(1, 3), T0(2, 3)), T1.get_minor<3, 3>(0, 0),
                           cv::Vec3d(T1(0, 3), T1(1, 3), T1(2, 3)), &pp.R, &pp.t);
    if (info.items.size() > 1) pp.overlap = io::ToDoubles(*info.items[1], what)[0];
    out.push_back(pp);
  }
  return out;
}

std::vector<std::string> MegaDepth1500SceneFiles(const std::string& dir) {
  std::vector<std::string> out;
  for (const char* s :
       {"0015_0.1_0.3.npz", "0015_0.3_0.5.npz", "0022_0.1_0.3.npz", "0022_0.3_0.5.npz", "0022_0.5_0.7.npz"})
    out.push_back(dir + "/" + s);
  return out;
}

std::vector<PosePair> ReadPairsCalibrated(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open pairs file");
  std::vector<PosePair> out;
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ss(line);
    PosePair p;
    double v[30];
    ss >> p.image0 >> p.image1;
    int k = 0;
    while (k < 30 && ss >> v[k]) ++k;
    std::string extra;
    if (k != 30 || (ss >> extra))
      throw std::runtime_error(path + ":" + std::to_string(n) +
                               ": expected 'name0 name1' + 30 numbers (K0, K1, R row-major, t)");
    p.K0 = cv::Matx33d(v);
    p.K1 = cv::Matx33d(v + 9);
    p.R = cv::Matx33d(v + 18);
    p.t = cv::Vec3d(v[27], v[28], v[29]);
    p.scene = path.substr(path.find_last_of('/') + 1);
    out.push_back(p);
  }
  return out;
}

void WritePairsCalibrated(const std::vector<PosePair>& pairs, const std::string& path) {
  std::ostringstream out;
  out << std::setprecision(17);
  for (const auto& p : pairs) {
    out << p.image0 << " " << p.image1;
    for (const cv::Matx33d* m : {&p.K0, &p.K1, &p.R})
      for (int k = 0; k < 9; ++k) out << " " << m->val[k];
    out << " " << p.t[0] << " " << p.t[1] << " " << p.t[2] << "\n";
  }
  util::WriteFileAtomically(path, out.str());
}

}  // namespace dedode::eval
