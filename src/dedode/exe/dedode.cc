// The `dedode` command-line tool: `dedode <subcommand> [options]`, `-h` on each.
#include <CLI/CLI.hpp>

#include <iostream>

#include "dedode/build_config.h"
#include "dedode/exe/commands.h"
#include "dedode/io/image.h"
#include "dedode/util/allocator.h"
#include "dedode/util/interrupt.h"

int main(int argc, char** argv) {
  dedode::util::InitStopSignals();  // first: SIGINT / SIGTERM go to one watcher thread (util/interrupt.h)
  dedode::util::InstallCachingAllocator();
  CLI::App app{"dedode: DeDoDe v2 keypoints, descriptions and matching (C++/libtorch)"};
  app.require_subcommand(1);
  app.option_defaults()->always_capture_default()->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);
  dedode::exe::Action run;
  // Subcommand table (name: purpose), as `dedode -h` lists it.
  dedode::exe::RegisterInfo(app, &run);            // info: keys and shapes of a checkpoint
  dedode::exe::RegisterDetect(app, &run);          // detect: keypoints (+ descriptions) of an image
  dedode::exe::RegisterMatch(app, &run);           // match: matches between two images
  dedode::exe::RegisterEval(app, &run);            // eval: megadepth1500 / homography benchmarks
#if DEDODE_HAVE_SYNTH
  dedode::exe::RegisterSynth(app, &run);  // synth: synthetic scenes with exact depth
#endif
  dedode::exe::RegisterBench(app, &run);           // bench: per-stage speed, GFLOP/s, peak RSS
  dedode::exe::RegisterBenchMatch(app, &run);      // bench-match: a matcher's speed and memory on N x N keypoints
  dedode::exe::RegisterPrepDetections(app, &run);  // prep-detections: prior detections from a COLMAP model
#if DEDODE_HAVE_TRAIN
  dedode::exe::RegisterTrain(app, &run);  // train detector | descriptor: the DeDoDe recipes
#endif
#if DEDODE_HAVE_INTEROP
  dedode::exe::RegisterExtract(app, &run);     // extract: a folder into an hloc features.h5; merge: join shards
  dedode::exe::RegisterMatchPairs(app, &run);  // match-pairs: pairs of a features.h5 into an hloc matches.h5
  dedode::exe::RegisterColmap(app, &run);      // colmap: a COLMAP database; sfm: the whole reconstruction
#endif
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    return run ? run() : 2;
  } catch (const std::exception& e) {
    std::cerr << "dedode: error: " << e.what() << "\n";
    return 1;
  }
}
