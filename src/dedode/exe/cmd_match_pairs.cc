// `dedode match-pairs --features features.h5 --pairs exhaustive|sequential|FILE -o matches.h5`.
#include <ATen/Parallel.h>

#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "dedode/exe/commands.h"
#include "dedode/exe/interop_steps.h"
#include "dedode/exe/progress_printer.h"
#include "dedode/feature/steerer.h"
#include "dedode/interop/features_h5.h"
#include "dedode/interop/pairs.h"
#include "dedode/util/device.h"
#include "dedode/util/interrupt.h"

namespace dedode::exe {

void AddPairFlags(CLI::App& app, PairFlags& f) {
  app.add_option("--pairs", f.pairs,
                 "Pairs: exhaustive (every pair), sequential (each image with the next --window), or a pairs file "
                 "(\"name0 name1\" per line, hloc's format)")
      ->capture_default_str();
  app.add_option("--window", f.window, "sequential: pairs of each image with the next K images")->capture_default_str();
  app.add_option("--pairs-out", f.pairs_out, "Also write the pairs used to this file (hloc pairs.txt)");
}

std::vector<interop::ImagePair> MakePairs(const PairFlags& f, const std::string& features_path) {
  std::vector<interop::ImagePair> pairs;
  if (f.pairs == "exhaustive" || f.pairs == "sequential") {
    const std::vector<std::string> names =
        interop::ListFeatureNames(io::H5File(features_path, io::H5File::Mode::kRead));
    pairs = f.pairs == "exhaustive" ? interop::ExhaustivePairs(names) : interop::SequentialPairs(names, f.window);
  } else {
    pairs = interop::ReadPairsFile(f.pairs);
  }
  if (!f.pairs_out.empty()) interop::WritePairsFile(pairs, f.pairs_out);
  return pairs;
}

interop::PairMatchingReport RunPairMatching(const std::string& features, const std::vector<interop::ImagePair>& pairs,
                                            const std::string& output, const feature::FeatureMatcher& matcher,
                                            const interop::PairMatchingOptions& options) {
  ProgressPrinter printer("match-pairs");
  std::cerr << "match-pairs: " << matcher.Summary();
  if (!options.steerer.empty())
    std::cerr << "; steerer " << options.steerer << ", " << options.steering.Summary(matcher.type());
  std::cerr << "\n";
  const interop::PairMatchingReport r =
      interop::MatchPairs(features, pairs, output, matcher, options, [&](const interop::PairMatchingProgress& p) {
        printer.Update(p.done, p.total, p.elapsed_s, std::to_string(p.matches) + " matches");
      });
  printer.Finish();
  std::cout << output << ": " << r.matched << " pairs matched, " << r.skipped << " already there (" << r.pairs
            << " pairs), " << r.total_matches << " matches, " << r.seconds << " s\n";
  if (r.stopped)
    std::cerr << "match-pairs: stopped by " << util::StopSignalName() << ": the " << r.matched
              << " pairs of this run are committed in " << output
              << ".parts (no temporary file left); run the same command again to resume\n";
  return r;
}

void CheckMatchingFits(const feature::FeatureMatcher& matcher, const std::string& steerer_spec, int64_t dim,
                       const std::string& descriptor, const char* command) {
  const std::string who = std::string(command) + ": descriptor " + descriptor + " gives " + std::to_string(dim) +
                          "-dimensional descriptions, but ";
  if (matcher.input_dim() > 0 && matcher.input_dim() != dim)
    throw std::invalid_argument(who + "the LightGlue weights take " + std::to_string(matcher.input_dim()) +
                                "-dimensional ones (input_dim): use the LightGlue trained for this descriptor "
                                "(--lightglue auto) or --matcher dual-softmax");
  if (steerer_spec.empty()) return;
  try {
    (void)feature::MakeSteerer(steerer_spec, int(dim));
  } catch (const std::exception& e) {
    throw std::invalid_argument(who + "the steerer does not fit them: " + e.what());
  }
}

namespace {

// match-pairs' --steerer: `auto` is the steerer `dedode extract` recorded for the
// descriptor of the first pair's first image (interop::ReadRecordedSteerer); a named
// steerer is checked against that record and a default `none` names a recorded one. Only
// C4, SO2[:order] and none are taken from a file (never a path to load).
std::string ResolvePairSteerer(SteerFlags& steer, const std::string& features,
                               const std::vector<interop::ImagePair>& pairs) {
  const bool want_auto = steer.steerer == "auto" || steer.steerer.empty();
  std::optional<std::string> recorded;
  std::string image, problem;
  if (!pairs.empty()) {
    image = pairs.front().first;
    const io::H5File h(features, io::H5File::Mode::kRead);
    if (!h.Exists(image + "/keypoints")) {
      problem = "'" + image + "' (the first pair's first image) is not in it";
    } else {
      try {
        recorded = interop::ReadRecordedSteerer(h, image);
      } catch (const std::exception& e) {
        problem = e.what();
      }
      if (recorded && !recorded->empty() && !feature::IsBuiltInSteererSpec(*recorded)) {
        problem =
            "the recorded steerer of '" + image + "' is '" + recorded->substr(0, 64) + "', not C4, SO2[:order] or none";
        recorded.reset();
      }
    }
  }
  if (want_auto) {
    if (pairs.empty()) {
      steer.steerer = "none";
    } else if (!recorded) {
      throw std::invalid_argument(
          "match-pairs: --steerer auto: " + features + ": " +
          (problem.empty() ? "no steerer recorded for '" + image +
                                 "' (written by hloc, by dedode before 2026-12-21, or from a descriptor dedode does "
                                 "not know)"
                           : problem) +
          ": name the steerer (SO2 for the bundled S, C4 for B-C4 / G-C4) or none");
    } else {
      steer.steerer = recorded->empty() ? "none" : *recorded;
    }
  } else if (!problem.empty()) {
    std::cerr << "match-pairs: warning: " << features << ": " << problem << " (ignored: --steerer " << steer.steerer
              << " is named)\n";
  } else if (recorded && steer.steerer == "none" && !recorded->empty()) {
    std::cerr << "match-pairs: note: the descriptor of " << features << " is steerable (" << *recorded
              << "); --steerer auto steers it for rotated collections\n";
  } else if (recorded && steer.steerer != "none" && recorded->empty()) {
    std::cerr << "match-pairs: warning: " << features << " records an upright descriptor (no steerer), but --steerer "
              << steer.steerer << " assumes a steerable one\n";
  } else if (recorded && steer.steerer != "none" &&
             steer.steerer.substr(0, steer.steerer.find(':')) != recorded->substr(0, recorded->find(':'))) {
    std::cerr << "match-pairs: warning: " << features << " records the steerer " << *recorded << " for its descriptor, "
              << "but --steerer " << steer.steerer << " is named\n";
  }
  return ResolveSteerFlags(steer, "", "match-pairs");
}

struct MatchPairsFlags {
  std::string features, output, device = "cpu";
  int threads = 0;  // --threads (0 = all cores)
  bool download = false;
  std::string shard = "1/1";  // --shard k/n | auto
  PairFlags pairs;
  MatchingFlags matching;
  SteerFlags steer = NoSteererByDefault();  // --steerer none unless named (auto: the steerer features.h5 records)
  interop::PairMatchingOptions options;
};

}  // namespace

void RegisterMatchPairs(CLI::App& app, Action* run) {
  auto f = std::make_shared<MatchPairsFlags>();
  auto* sub =
      app.add_subcommand("match-pairs", "Match image pairs of a features.h5 into an hloc matches.h5 (resumable)");
  sub->add_option("--features", f->features, "features.h5 (dedode extract)")->required();
  sub->add_option("-o,--output", f->output, "matches.h5 to write or complete")->required();
  AddPairFlags(*sub, f->pairs);
  AddMatchingFlags(*sub, f->matching);
  AddSteerFlags(*sub, f->steer,
                "Rotation steerer for rotated image collections: C4, SO2[:order] (default order 8; the bundled S's), a "
                "steerer file[:order], auto (the one dedode extract recorded in features.h5 for the descriptor: SO2:8 "
                "for the bundled S, none for upright ones), or none. Dual-softmax max-sim costs order x the "
                "similarities; LightGlue adds a turn estimate on subsets per pair");
  sub->add_option("--device", f->device, "cpu, cuda or cuda:N")->capture_default_str();
  sub->add_option("--threads", f->threads, "CPU threads (0 = all cores)")->capture_default_str();
  sub->add_flag("--download", f->download, "Download missing official LightGlue weights (dedodeb, dedodeg)");
  sub->add_option("--shard", f->shard,
                  "k/n: match only shard k of n of the pair list (contiguous blocks, sizes within one pair; each shard "
                  "its own -o, joined by `dedode merge`); auto: the array job's task (as extract --shard auto)")
      ->capture_default_str();
  sub->add_flag("--as-half", f->options.as_half, "Store matching_scores0 as float16 (hloc's dtype)");
  sub->add_option("--commit-every", f->options.commit_every, "Pairs per committed part (lost to a kill at most)")
      ->capture_default_str();
  sub->add_option("--cache-mb", f->options.cache_mb, "Descriptions kept in memory between pairs (MiB)")
      ->capture_default_str();
  sub->callback([run, f] {
    *run = [f] {
      if (f->threads < 0) throw std::invalid_argument("--threads must be >= 0");
      if (f->threads > 0) at::set_num_threads(f->threads);
      std::vector<interop::ImagePair> pairs = MakePairs(f->pairs, f->features);
      f->options.steerer = ResolvePairSteerer(f->steer, f->features, pairs);
      f->options.steering = f->steer.steering;
      f->options.Check();
      int k = 1, n = 1;
      ParseShard(f->shard, &k, &n, "match-pairs");
      const auto matcher = MakeMatcherFromFlags(f->matching, "", util::ParseDevice(f->device), f->download);
      if (n > 1) {
        // On the whole list: two clashing pairs in different shards would each pass in their own.
        interop::CheckPairKeysDistinct(pairs, "match-pairs");
        const size_t all = pairs.size();
        pairs = interop::PairsOfShard(pairs, k, n);
        std::cerr << "match-pairs: shard " << k << "/" << n << ": " << pairs.size() << " of " << all << " pairs\n";
      }
      util::StopSignals stop("match-pairs");
      return RunPairMatching(f->features, pairs, f->output, *matcher, f->options).stopped ? util::StopExitCode() : 0;
    };
  });
}

}  // namespace dedode::exe
