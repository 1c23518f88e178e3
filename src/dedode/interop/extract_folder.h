// Features for a whole image folder into one hloc-layout features.h5 (features_h5.h):
// resumable and crash-safe (h5_parts.h: images already in the file or in committed parts of
// a killed run are skipped), shardable across machines (--shard k/n, joined by
// MergeH5Files), with image decoding on a second thread, overlapped with the networks.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "dedode/feature/extractor.h"
#include "dedode/interop/features_h5.h"

namespace dedode::interop {

struct FolderExtractionOptions {
  std::string images_dir;          // images under it, recursively (io::ListImages); names are relative to it
  std::vector<std::string> names;  // only these names (relative to images_dir); empty: every image
  std::string output;              // the features.h5 to write or complete
  FeaturesH5Options h5;            // stored dtypes
  int shard_index = 1;             // this machine's shard k of shard_count (1-based)
  int shard_count = 1;             // n machines: an image goes to shard 1 + FNV-1a(name) mod n
  int commit_every = 16;           // images per committed part file (work lost to a kill at most)
  double commit_seconds = 60;      // also commit when the open part is older than this
  int prefetch = 2;                // decoded images queued ahead of the networks (>= 1)
  void Check() const;              // throws std::invalid_argument naming the bad option
};

struct FolderExtractionProgress {
  int64_t done = 0, total = 0;  // images extracted (or failed) in this run, and to do
  double elapsed_s = 0;
  std::string name;       // the image just finished
  int64_t keypoints = 0;  // its keypoint count
};

struct FolderExtractionReport {
  int64_t listed = 0;                 // images in the folder (or names given, each once)
  int64_t repeated = 0;               // names given more than once (extracted once)
  int64_t in_shard = 0;               // of these, in this shard
  int64_t skipped = 0;                // already in the output (or its committed parts)
  int64_t extracted = 0;              // written in this run
  std::vector<std::string> failures;  // "name: reason" for images that could not be read
  int resumed_parts = 0;              // parts of an interrupted run found and kept
  double seconds = 0;                 // wall time of the run
  int64_t keypoints = 0;              // total keypoints written
  bool stopped = false;               // a stop signal (util/interrupt.h) ended the run early: what was extracted is
                                      // committed in OUTPUT.parts, and the next run with the same OUTPUT resumes it
};

// The shard (1..count) an image name belongs to: 1 + FNV-1a-64(name) mod count. Stable
// when images are added, so shards can be re-run on a growing collection.
int ShardOf(const std::string& name, int count);

// Extracts every image of the folder (or `names`) in this shard that the output does not
// hold yet. `progress` is called after each image. Images that cannot be decoded are
// listed in the report's failures (the others are still written).
FolderExtractionReport ExtractFolder(feature::Extractor& extractor, const FolderExtractionOptions& options,
                                     const std::function<void(const FolderExtractionProgress&)>& progress = {});

}  // namespace dedode::interop
