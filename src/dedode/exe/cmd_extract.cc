// `dedode extract IMAGES_DIR -o features.h5` (hloc features.h5 for a folder) and
// `dedode merge A.h5 B.h5 ... -o OUT.h5` (shards or match files joined).
#include <ATen/Parallel.h>

#include <cctype>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <utility>

#include "dedode/exe/commands.h"
#include "dedode/exe/common.h"
#include "dedode/exe/interop_steps.h"
#include "dedode/exe/progress_printer.h"
#include "dedode/feature/steerer.h"
#include "dedode/interop/extract_folder.h"
#include "dedode/interop/h5_parts.h"
#include "dedode/util/interrupt.h"

namespace dedode::exe {
namespace {

struct ExtractFlags {
  CommonFlags common;
  interop::FolderExtractionOptions folder;
  std::string shard = "1/1";  // --shard k/n
  std::string image_list;     // --image-list: names to extract, one per line
};

}  // namespace

interop::FolderExtractionReport RunFolderExtraction(CommonFlags& common, interop::FolderExtractionOptions folder,
                                                    const std::function<void(const feature::Extractor&)>& ready) {
  const feature::ExtractorOptions opts = Finalize(common);
  auto detector = LoadDetectorFromFlags(common);
  auto descriptor = LoadDescriptorFromFlags(common);
  feature::Extractor ex(std::move(detector), std::move(descriptor), opts);  // moved: the engine keeps the only weights
  std::cerr << "engine: " << ex.EngineSummary() << "\n";
  if (ready) ready(ex);
  // The descriptor's steerer where it is known (match-pairs --steerer auto reads it).
  folder.h5.steerer = feature::KnownSteererSpec(common.descriptor);
  ProgressPrinter printer("extract");
  const interop::FolderExtractionReport r =
      interop::ExtractFolder(ex, folder, [&](const interop::FolderExtractionProgress& p) {
        printer.Update(p.done, p.total, p.elapsed_s, p.name + " (" + std::to_string(p.keypoints) + " kp)");
      });
  printer.Finish();
  std::cout << folder.output << ": " << r.extracted << " images extracted, " << r.skipped << " already there (shard "
            << folder.shard_index << "/" << folder.shard_count << ": " << r.in_shard << " of " << r.listed << " images";
  if (r.repeated) std::cout << "; " << r.repeated << " repeated names of the list extracted once";
  if (r.resumed_parts) std::cout << "; resumed " << r.resumed_parts << " committed parts";
  std::cout << "), " << r.keypoints << " keypoints, " << r.seconds << " s";
  if (r.extracted) std::cout << " (" << 1000.0 * r.seconds / double(r.extracted) << " ms/image)";
  std::cout << "\n";
  for (const std::string& f : r.failures) std::cerr << "dedode: extract: skipped unreadable image " << f << "\n";
  if (r.stopped)
    std::cerr << "extract: stopped by " << util::StopSignalName() << ": the " << r.extracted
              << " images of this run are committed in " << folder.output
              << ".parts (no temporary file left); run the same command again to resume\n";
  return r;
}

namespace {

// One image name per line (blank lines and '#' comments skipped), as hloc's image_list.
std::vector<std::string> ReadNameList(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open image list");
  std::vector<std::string> names;
  std::string line;
  while (std::getline(in, line)) {
    while (!line.empty() && std::isspace(static_cast<unsigned char>(line.back()))) line.pop_back();
    size_t start = 0;
    while (start < line.size() && std::isspace(static_cast<unsigned char>(line[start]))) ++start;
    if (start < line.size() && line[start] != '#') names.push_back(line.substr(start));
  }
  if (names.empty()) throw std::invalid_argument(path + ": no image names in the image list");
  return names;
}

int RunExtract(ExtractFlags& f) {
  ParseShard(f.shard, &f.folder.shard_index, &f.folder.shard_count, "extract");
  if (!f.image_list.empty()) f.folder.names = ReadNameList(f.image_list);
  f.folder.Check();
  util::StopSignals stop("extract");
  const interop::FolderExtractionReport r = RunFolderExtraction(f.common, f.folder);
  if (r.stopped) return util::StopExitCode();
  return r.failures.empty() ? 0 : 1;
}

struct MergeFlags {
  std::vector<std::string> inputs;
  std::string output;
  bool keep_first = false;
};

}  // namespace

void RegisterExtract(CLI::App& app, Action* run) {
  auto f = std::make_shared<ExtractFlags>();
  auto* sub = app.add_subcommand(
      "extract", "Features of every image under a folder into an hloc features.h5 (resumable, shardable)");
  sub->add_option("images", f->folder.images_dir, "Image folder (searched recursively; names are relative to it)")
      ->required();
  sub->add_option("-o,--output", f->folder.output, "features.h5 to write or complete")->required();
  AddCommonFlags(*sub, f->common, /*descriptor_default=*/true);
  sub->add_option("--image-list", f->image_list,
                  "Extract only the names in this file (one per line, relative to the folder)");
  sub->add_flag("--as-half", f->folder.h5.as_half, "Store descriptors and scores as float16 (keypoints stay float32)");
  sub->add_option("--shard", f->shard,
                  "k/n: extract only shard k of n (1 + FNV-1a(name) mod n); auto: the array job's task (Slurm "
                  "SLURM_ARRAY_TASK_ID, Kubernetes JOB_COMPLETION_INDEX + DEDODE_SHARD_COUNT)")
      ->capture_default_str();
  sub->add_option("--commit-every", f->folder.commit_every, "Images per committed part (lost to a kill at most)")
      ->capture_default_str();
  sub->add_option("--commit-seconds", f->folder.commit_seconds, "Commit the open part after this many seconds")
      ->capture_default_str();
  sub->add_option("--prefetch", f->folder.prefetch, "Images decoded ahead of the networks")->capture_default_str();
  sub->callback([run, f] { *run = [f] { return RunExtract(*f); }; });

  auto m = std::make_shared<MergeFlags>();
  auto* merge = app.add_subcommand("merge", "Join features.h5 shards (or matches.h5 files) into one file");
  merge->add_option("inputs", m->inputs, "Input .h5 files")->required();
  merge
      ->add_option(
          "-o,--output", m->output,
          "Merged .h5 (may be one of the inputs; when it is the first, the others' groups are added to a copy of it)")
      ->required();
  merge->add_flag("--keep-first", m->keep_first,
                  "Keep the first copy of a group found in several inputs (default: refuse)");
  merge->callback([run, m] {
    *run = [m] {
      util::FileLock lock(m->output);
      const auto duplicates = m->keep_first ? interop::DuplicateGroups::kKeepFirst : interop::DuplicateGroups::kRefuse;
      // -o is the first input: extended (a copy of it plus the others' groups), not rebuilt.
      // The non-throwing overloads: an unreadable -o is then not "the first input", and
      // the merge's own open names the file and the reason.
      std::error_code ec;
      const bool extend =
          std::filesystem::exists(m->output, ec) && std::filesystem::equivalent(m->inputs.front(), m->output, ec);
      const interop::MergeReport r =
          extend ? interop::AppendToCopyOf(m->inputs.front(), {m->inputs.begin() + 1, m->inputs.end()}, m->output,
                                           duplicates)
                 : interop::MergeH5Files(m->inputs, m->output, duplicates);
      std::cout << m->output << ": " << r.groups << " groups from " << m->inputs.size() << " files";
      if (r.duplicates) std::cout << " (" << r.duplicates << " duplicates dropped)";
      std::cout << "\n";
      return 0;
    };
  });
}

}  // namespace dedode::exe
