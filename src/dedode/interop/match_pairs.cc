#include "dedode/interop/match_pairs.h"

#include <ATen/ATen.h>

#include <algorithm>
#include <list>
#include <optional>
#include <set>
#include <stdexcept>
#include <unordered_map>
#include <unordered_set>

#include "dedode/interop/features_h5.h"
#include "dedode/interop/h5_parts.h"
#include "dedode/interop/matches_h5.h"
#include "dedode/util/device.h"
#include "dedode/util/interrupt.h"
#include "dedode/util/process_stats.h"

namespace dedode::interop {

void PairMatchingOptions::Check() const {
  if (commit_every < 1) throw std::invalid_argument("match-pairs: --commit-every must be >= 1");
  if (!(commit_seconds > 0)) throw std::invalid_argument("match-pairs: --commit-seconds must be > 0");
  if (cache_mb < 0) throw std::invalid_argument("match-pairs: --cache-mb must be >= 0");
  steering.Check();
}

namespace {

// Features of recently used images, least recently used dropped first.
class FeatureCache {
 public:
  FeatureCache(const io::H5File& file, int64_t budget_bytes, c10::Device device)
      : file_(file), budget_(budget_bytes), device_(device) {}
  const feature::ImageFeatures& Get(const std::string& name) {
    auto it = map_.find(name);
    if (it != map_.end()) {
      order_.splice(order_.begin(), order_, it->second.second);
      return it->second.first;
    }
    feature::ImageFeatures f = ReadFeatures(file_, name);
    if (!f.descriptions.defined())
      throw std::runtime_error(file_.path() + ": image '" + name + "' has keypoints but no descriptors");
    const int64_t bytes = Bytes(f);
    while (!order_.empty() && used_ + bytes > budget_) {
      used_ -= Bytes(map_.at(order_.back()).first);
      map_.erase(order_.back());
      order_.pop_back();
    }
    order_.push_front(name);
    used_ += bytes;
    auto& slot = map_[name];
    f.keypoints = f.keypoints.to(device_);  // kept where the matcher runs: no copy per pair
    f.descriptions = f.descriptions.to(device_);
    slot = {std::move(f), order_.begin()};
    return slot.first;
  }

 private:
  static int64_t Bytes(const feature::ImageFeatures& f) {
    return (f.descriptions.numel() + f.keypoints.numel() + f.scores.numel()) * 4;
  }
  const io::H5File& file_;
  int64_t budget_, used_ = 0;
  c10::Device device_;
  std::list<std::string> order_;
  std::unordered_map<std::string, std::pair<feature::ImageFeatures, std::list<std::string>::iterator>> map_;
};

// Before any pair: every image to be matched must come from one descriptor. Images whose
// descriptions differ in dimension, or whose recorded steerers differ (features_h5.h; e.g.
// S's SO2:8 next to S-upright's none, both 128-d), are a merge of two extractions, whose
// matches would be meaningless: refused, naming one image of each. Images recording no
// steerer (hloc's files) are compared by dimension only.
void CheckOneDescriptor(const io::H5File& features, const std::vector<ImagePair>& pairs) {
  std::set<std::string> names;
  for (const auto& [a, b] : pairs) names.insert({a, b});
  std::string dim_image, steerer_image, steerer;
  int64_t dim = -1;
  for (const std::string& n : names) {
    if (!features.Exists(n + "/descriptors")) continue;  // ReadFeatures names it at its pair
    const std::vector<int64_t> shape = features.DatasetShape(n + "/descriptors");
    if (shape.size() == 2) {  // (D, N) as hloc stores it; other ranks are ReadFeatures' error
      if (dim < 0) dim = shape[0], dim_image = n;
      if (shape[0] != dim)
        throw std::runtime_error(features.path() + " mixes descriptors: '" + dim_image + "' has " +
                                 std::to_string(dim) + "-dimensional descriptions, '" + n + "' " +
                                 std::to_string(shape[0]) + "-dimensional; match features of one descriptor");
    }
    const std::optional<std::string> r = ReadRecordedSteerer(features, n);
    if (!r) continue;
    if (steerer_image.empty()) steerer = *r, steerer_image = n;
    if (*r != steerer)
      throw std::runtime_error(features.path() + " mixes descriptors: '" + steerer_image + "' records steerer '" +
                               (steerer.empty() ? "none" : steerer) + "', '" + n + "' '" + (r->empty() ? "none" : *r) +
                               "' (extracted with different descriptors); match features of one descriptor");
  }
}

}  // namespace

PairMatchingReport MatchPairs(const std::string& features_path, const std::vector<ImagePair>& pairs,
                              const std::string& output, const feature::FeatureMatcher& matcher,
                              const PairMatchingOptions& o,
                              const std::function<void(const PairMatchingProgress&)>& progress) {
  o.Check();
  const auto t0 = util::Clock::now();
  const io::H5File features(features_path, io::H5File::Mode::kRead);
  const std::vector<std::string> listed = ListFeatureNames(features);
  const std::set<std::string> have(listed.begin(), listed.end());
  std::vector<std::string> missing;
  for (const auto& [a, b] : pairs) {
    if (a == b) throw std::invalid_argument("match-pairs: a pair of '" + a + "' with itself");
    for (const std::string* n : {&a, &b})
      if (!have.count(*n) && missing.size() < 5 && std::find(missing.begin(), missing.end(), *n) == missing.end())
        missing.push_back(*n);
  }
  if (!missing.empty()) {
    std::string list;
    for (const std::string& n : missing) list += (list.empty() ? "'" : ", '") + n + "'";
    throw std::runtime_error(features_path + ": no features for " + list +
                             " (names are relative to the image folder, as `dedode extract` writes them)");
  }

  CheckPairKeysDistinct(pairs, "match-pairs");  // before the output is touched
  CheckOneDescriptor(features, pairs);
  PartedH5Writer writer(output);
  PairMatchingReport report;
  std::vector<size_t> todo;  // indices into `pairs`: 8 bytes per pair, not a copy of the names
  {
    // Each unordered pair once, keyed by the smaller of its two NamesToPair keys (the
    // names' '/' become '-', so the two orders of one pair give the same key, and so do
    // names that differ only there, as in hloc). Freed before the matching.
    std::unordered_set<std::string> seen;
    seen.reserve(pairs.size());
    for (size_t i = 0; i < pairs.size(); ++i) {
      const auto& [a, b] = pairs[i];
      const std::string ab = NamesToPair(a, b), ba = NamesToPair(b, a);
      if (!seen.insert(std::min(ab, ba)).second) continue;
      ++report.pairs;
      if (writer.IsDone(ab) || writer.IsDone(ba))
        ++report.skipped;
      else
        todo.push_back(i);
    }
  }
  FeatureCache cache(features, o.cache_mb << 20, matcher.options().device);
  PairMatchingProgress p;
  p.total = static_cast<int64_t>(todo.size());
  auto part_opened = util::Clock::now();
  std::optional<feature::Steerer> steerer;  // built for the descriptions' dimension at the first pair
  for (const size_t i : todo) {
    const auto& [a, b] = pairs[i];
    const feature::ImageFeatures fa = cache.Get(a);  // a copy of the handles: Get(b) may evict a
    const feature::ImageFeatures& fb = cache.Get(b);
    if (!o.steerer.empty() && !steerer) steerer = feature::MakeSteerer(o.steerer, int(fa.descriptions.size(1)));
    const feature::Matches m = steerer ? feature::MatchSteered(matcher, fa, fb, *steerer, o.steering).match.matches
                                       : matcher.Match(fa, fb).matches;
    if (writer.pending() == 0) part_opened = util::Clock::now();
    WritePairMatches(writer.Current(), a, b, m, fa.keypoints.size(0), fb.keypoints.size(0), o.as_half);
    writer.MarkWritten(NamesToPair(a, b));
    ++report.matched;
    p.matches = m.indices.size(0);
    report.total_matches += p.matches;
    if (writer.pending() >= o.commit_every || util::SecondsSince(part_opened) >= o.commit_seconds) writer.Commit();
    ++p.done;
    p.elapsed_s = util::SecondsSince(t0);
    if (progress) progress(p);
    if (util::StopRequested()) {
      report.stopped = true;
      break;
    }
  }
  writer.End(report.stopped);
  report.seconds = util::SecondsSince(t0);
  return report;
}

}  // namespace dedode::interop
