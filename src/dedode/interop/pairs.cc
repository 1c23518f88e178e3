#include "dedode/interop/pairs.h"

#include <algorithm>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <unordered_map>
#include <unordered_set>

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

void CheckPairsFileNames(const std::vector<ImagePair>& pairs, const std::string& where) {
  for (const auto& [a, b] : pairs) {
    for (const std::string* n : {&a, &b})
      if (n->empty() || n->find_first_of(" \t\r\n") != std::string::npos)
        throw std::invalid_argument(where + ": image name '" + *n + "' is empty or contains blanks");
    if (a[0] == '#' && b[0] == '#')
      throw std::invalid_argument(where + ": both names of the pair ('" + a + "', '" + b +
                                  "') start with '#', which makes the line a comment; rename one of the images");
  }
}

void WritePairsFile(const std::vector<ImagePair>& pairs, const std::string& path) {
  CheckPairsFileNames(pairs, path);
  std::ostringstream out;
  for (const auto& [a, b] : pairs) {
    // A line starting with '#' is a comment to COLMAP's matches_importer and to our reader:
    // a pair with such a name is written with that name second (the order of a pair does not
    // matter to either; matches.h5 lookups try both).
    if (a[0] == '#')
      out << b << ' ' << a << '\n';
    else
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

void CheckPairKeysDistinct(const std::vector<ImagePair>& pairs, const std::string& where) {
  // Two pairs clash when they are different pairs with one matches.h5 group (under either
  // order): each pair's smaller key -> the first pair that had it.
  std::unordered_map<std::string, size_t> by_key;
  by_key.reserve(pairs.size());
  for (size_t i = 0; i < pairs.size(); ++i) {
    const auto& [a, b] = pairs[i];
    if ((a + b).find('/') == std::string::npos && (a + b).find('-') == std::string::npos) continue;  // no clash
    const auto [it, fresh] = by_key.emplace(std::min(NamesToPair(a, b), NamesToPair(b, a)), i);
    if (fresh) continue;
    const auto& [c, d] = pairs[it->second];
    if ((a == c && b == d) || (a == d && b == c)) continue;  // the same pair again
    throw std::runtime_error(where + ": the pairs (" + c + ", " + d + ") and (" + a + ", " + b +
                             ") have the same hloc pair key (a '/' of a name is a '-' of the other's), so they "
                             "would share one group of matches.h5; rename one of the images");
  }
}

std::vector<ImagePair> PairsOfShard(const std::vector<ImagePair>& pairs, int k, int n) {
  if (n < 1 || k < 1 || k > n)
    throw std::invalid_argument("PairsOfShard: shard " + std::to_string(k) + "/" + std::to_string(n) +
                                " needs 1 <= k <= n");
  // Each unordered pair once (its first occurrence) before the split: hloc's retrieval
  // lists often hold both (a, b) and (b, a), which could otherwise fall in two shards and be
  // matched twice (and then refused by `dedode merge` without --keep-first).
  std::vector<size_t> unique;
  unique.reserve(pairs.size());
  {
    std::unordered_set<std::string> seen;
    seen.reserve(pairs.size());
    for (size_t i = 0; i < pairs.size(); ++i) {
      const auto& [a, b] = pairs[i];
      // '\n' cannot be in a name (the pairs file is line-based), so the key is unambiguous.
      if (seen.insert(a < b ? a + '\n' + b : b + '\n' + a).second) unique.push_back(i);
    }
  }
  const size_t total = unique.size();
  const size_t lo = total * size_t(k - 1) / size_t(n), hi = total * size_t(k) / size_t(n);
  std::vector<ImagePair> out;
  out.reserve(hi - lo);
  for (size_t i = lo; i < hi; ++i) out.push_back(pairs[unique[i]]);
  return out;
}

}  // namespace dedode::interop
