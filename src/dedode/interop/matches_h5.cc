#include "dedode/interop/matches_h5.h"

#include <ATen/ATen.h>

#include <stdexcept>

#include "dedode/interop/pairs.h"

namespace dedode::interop {
namespace {

constexpr int64_t kMaxKeypoints = int64_t(1) << 24;

}  // namespace

void WritePairMatches(io::H5File& file, const std::string& name0, const std::string& name1, const feature::Matches& m,
                      int64_t n0, int64_t n1, bool as_half) {
  const std::string key = NamesToPair(name0, name1);
  io::CheckH5Name(key, file.path() + ": pair");
  if (n0 < 0 || n1 < 0 || n0 > kMaxKeypoints || n1 > kMaxKeypoints)
    throw std::invalid_argument(file.path() + ": pair '" + key + "': keypoint counts out of range");
  if (n1 > INT32_MAX) throw std::invalid_argument(file.path() + ": pair '" + key + "': too many keypoints for int32");
  if (!m.indices.defined() || m.indices.dim() != 2 || m.indices.size(1) != 2 || !m.probabilities.defined() ||
      m.probabilities.dim() != 1 || m.probabilities.size(0) != m.indices.size(0))
    throw std::invalid_argument(file.path() + ": pair '" + key + "': matches must be (K, 2) with (K,) probabilities");
  const at::Tensor idx = m.indices.cpu().to(at::kLong).contiguous();
  const at::Tensor prob = m.probabilities.cpu().to(at::kFloat).contiguous();
  at::Tensor matches0 = at::full({n0}, -1, at::kInt);
  at::Tensor scores0 = at::zeros({n0}, at::kFloat);
  auto mi = idx.accessor<int64_t, 2>();
  auto pi = prob.accessor<float, 1>();
  auto m0 = matches0.accessor<int32_t, 1>();
  auto s0 = scores0.accessor<float, 1>();
  for (int64_t k = 0; k < idx.size(0); ++k) {
    const int64_t i = mi[k][0], j = mi[k][1];
    if (i < 0 || i >= n0 || j < 0 || j >= n1)
      throw std::invalid_argument(file.path() + ": pair '" + key + "': match (" + std::to_string(i) + ", " +
                                  std::to_string(j) + ") outside " + std::to_string(n0) + " x " + std::to_string(n1) +
                                  " keypoints");
    if (m0[i] != -1)
      throw std::invalid_argument(file.path() + ": pair '" + key + "': keypoint " + std::to_string(i) +
                                  " of image 0 is matched twice");
    m0[i] = static_cast<int32_t>(j);
    s0[i] = pi[k];
  }
  file.WriteDataset(key + "/matches0", matches0);
  file.WriteDataset(key + "/matching_scores0", as_half ? scores0.to(at::kHalf) : scores0);
}

PairMatchesRead ReadPairMatches(const io::H5File& file, const std::string& name0, const std::string& name1) {
  PairMatchesRead r;
  std::string key = NamesToPair(name0, name1);
  bool reverse = false;
  if (!file.Exists(key + "/matches0")) {
    key = NamesToPair(name1, name0);
    reverse = true;
    if (!file.Exists(key + "/matches0")) return r;
  }
  r.found = true;
  r.reversed = reverse;
  const at::Tensor m0 = file.ReadDataset(key + "/matches0", at::kLong, 1, kMaxKeypoints);
  r.rows = m0.size(0);
  const at::Tensor s0 = file.Exists(key + "/matching_scores0")
                            ? file.ReadDataset(key + "/matching_scores0", at::kFloat, 1, kMaxKeypoints)
                            : at::ones({m0.size(0)}, at::kFloat);
  if (s0.size(0) != m0.size(0))
    throw std::runtime_error(file.path() + ": pair '" + key + "': " + std::to_string(s0.size(0)) + " scores for " +
                             std::to_string(m0.size(0)) + " matches0");
  if ((m0 < -1).any().item<bool>())
    throw std::runtime_error(file.path() + ": pair '" + key + "': matches0 holds an index below -1");
  const at::Tensor i = at::nonzero(m0 != -1).flatten();
  r.indices = at::stack({i, m0.index_select(0, i)}, 1);
  if (reverse) r.indices = r.indices.flip({1}).contiguous();
  r.scores = s0.index_select(0, i);
  return r;
}

}  // namespace dedode::interop
