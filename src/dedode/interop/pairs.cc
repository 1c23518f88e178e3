#include "dedode/interop/pairs.h"

#include <algorithm>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "dedode/util/atomic_file.h"

namespace dedode::interop {

std::vector<ImagePair> ExhaustivePairs(const std::vector<std::string>& names) {
  std::vector<ImagePair> pairs;
  pairs.reserve(names.size() * (names.size() > 0 ? names.size() - 1 : 0) / 2);
  for (size_t i = 0; i < names.size(); ++i)
    for (size_t j = i + 1; j < names.size(); ++j) pairs.emplace_back(names[i], names[j]);
  return pairs;
}

std::vector<ImagePair> SequentialPairs(const std::vector<std::string>& names, int window) {
  if (window < 1) throw std::invalid_argument("sequential pairs: --window must be >= 1, got " + std::to_string(window));
  std::vector<ImagePair> pairs;
  for (size_t i = 0; i < names.size(); ++i)
    for (size_t j = i + 1; j < names.size() && j <= i + static_cast<size_t>(window); ++j)
      pairs.emplace_back(names[i], names[j]);
  return pairs;
}

std::vector<ImagePair> ReadPairsFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open pairs file");
  std::vector<ImagePair> pairs;
  std::string line;
  for (int64_t no = 1; std::getline(in, line); ++no) {
    if (line.size() > 1 << 16) throw std::runtime_error(path + ":" + std::to_string(no) + ": line too long");
    std::istringstream ss(line);
    std::string a, b;
    if (!(ss >> a) || a[0] == '#') continue;
    if (!(ss >> b))
      throw std::runtime_error(path + ":" + std::to_string(no) + ": expected two image names, got '" + line + "'");
    if (a == b) throw std::runtime_error(path + ":" + std::to_string(no) + ": pair of '" + a + "' with itself");
    pairs.emplace_back(a, b);
  }
  return pairs;
}

void WritePairsFile(const std::vector<ImagePair>& pairs, const std::string& path) {
  std::ostringstream out;
  for (const auto& [a, b] : pairs) {
    for (const std::string* n : {&a, &b})
      if (n->empty() || n->find_first_of(" \t\r\n") != std::string::npos)
        throw std::invalid_argument(path + ": image name '" + *n + "' is empty or contains blanks");
    out << a << ' ' << b << '\n';
  }
  util::WriteFileAtomically(path, out.str());
}

std::string NamesToPair(const std::string& name0, const std::string& name1) {
  std::string a = name0, b = name1;
  std::replace(a.begin(), a.end(), '/', '-');
  std::replace(b.begin(), b.end(), '/', '-');
  return a + "/" + b;
}

std::vector<ImagePair> PairsOfShard(const std::vector<ImagePair>& pairs, int k, int n) {
  if (n < 1 || k < 1 || k > n)
    throw std::invalid_argument("PairsOfShard: shard " + std::to_string(k) + "/" + std::to_string(n) +
                                " needs 1 <= k <= n");
  const size_t total = pairs.size();
  const size_t lo = total * size_t(k - 1) / size_t(n), hi = total * size_t(k) / size_t(n);
  return std::vector<ImagePair>(pairs.begin() + std::ptrdiff_t(lo), pairs.begin() + std::ptrdiff_t(hi));
}

}  // namespace dedode::interop
