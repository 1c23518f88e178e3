// `dedode colmap` (a COLMAP 3.8 database from features.h5 + matches.h5) and `dedode sfm`
// (extract -> match-pairs -> database -> `colmap matches_importer` -> `colmap mapper`).
#include <fcntl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>

#include "dedode/exe/commands.h"
#include "dedode/exe/interop_steps.h"
#include "dedode/interop/colmap_import.h"
#include "dedode/io/colmap_model.h"
#include "dedode/io/image_list.h"
#include "dedode/util/device.h"
#include "dedode/util/interrupt.h"
#include "dedode/util/progress.h"
#include "dedode/util/process_stats.h"

namespace dedode::exe {
namespace fs = std::filesystem;
namespace {

struct ColmapFlags {
  std::string images, features, matches, database, pairs;
  interop::ColmapImportOptions options;
};

void AddImportFlags(CLI::App& app, interop::ColmapImportOptions& o) {
  app.add_option("--camera-model", o.camera_model, "SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL or OPENCV")
      ->capture_default_str();
  app.add_flag("--single-camera", o.single_camera, "One camera shared by all images");
  app.add_option("--cameras", o.known_cameras,
                 "Known cameras: a COLMAP model folder (text or binary) whose cameras are used for the images of "
                 "the same name (sfm: kept fixed by the mapper)");
  app.add_option("--default-focal-factor", o.default_focal_factor, "Focal = factor * max(W, H) without EXIF")
      ->capture_default_str();
}

// Prints the import's summary; false (after saying so) when a stop signal abandoned it.
// The pairs step's refusals (pairs.txt names, hloc key clashes: interop/pairs.h) on the
// pairs the flags will make from the folder's names, before the extraction. Exhaustive
// pairs are checked by name (every two names are paired, and share a third image from 3 on)
// instead of being listed; an image that fails to decode later changes the pairs a little,
// and the pairs step checks them again.
void CheckPlannedPairs(const PairFlags& flags, std::vector<std::string> names) {
  std::sort(names.begin(), names.end());  // as MakePairs lists features.h5
  std::vector<interop::ImagePair> planned;
  if (flags.pairs == "exhaustive") {
    std::vector<std::string> hashed;
    for (const std::string& n : names)
      if (n[0] == '#') hashed.push_back(n);
    if (hashed.size() >= 2) planned.emplace_back(hashed[0], hashed[1]);
    if (names.size() >= 3) {
      std::map<std::string, std::string> by_key;  // name with '/' as '-' -> the name
      for (const std::string& n : names) {
        std::string k = n;
        std::replace(k.begin(), k.end(), '/', '-');
        const auto [it, fresh] = by_key.emplace(k, n);
        if (!fresh) {
          const std::string& third = names[0] != n && names[0] != it->second   ? names[0]
                                     : names[1] != n && names[1] != it->second ? names[1]
                                                                               : names[2];
          planned.emplace_back(it->second, third);
          planned.emplace_back(n, third);
          break;
        }
      }
    }
  } else if (flags.pairs == "sequential") {
    planned = interop::SequentialPairs(names, flags.window);
  } else {
    planned = interop::ReadPairsFile(flags.pairs);
  }
  interop::CheckPairsFileNames(planned, "sfm");
  interop::CheckPairKeysDistinct(planned, "sfm");
}

bool PrintImport(const std::string& db, const interop::ColmapImportReport& r) {
  if (r.stopped) {
    std::cerr << "colmap: stopped by " << util::StopSignalName() << ": " << db
              << " not written (an existing one is untouched; nothing else to keep: the import reads "
                 "features.h5 and matches.h5 only); run the same command again\n";
    return false;
  }
  std::cout << db << ": " << r.images << " images, " << r.cameras << " cameras (" << r.exif_focals
            << " focal lengths from EXIF";
  if (r.known_cameras) std::cout << ", " << r.known_cameras << " known";
  std::cout << "), " << r.pairs << " pairs, " << r.matches << " matches\n";
  return true;
}

// The last `n` lines of a text file.
std::string Tail(const std::string& path, int n) {
  std::ifstream in(path);
  std::vector<std::string> lines;
  std::string line;
  while (std::getline(in, line)) {
    lines.push_back(line);
    if (static_cast<int>(lines.size()) > n) lines.erase(lines.begin());
  }
  std::string out;
  for (const std::string& l : lines) out += "  " + l + "\n";
  return out;
}

// Runs argv (no shell) with stdout and stderr appended to `log`; throws with the log's
// tail when it cannot start or exits non-zero. A stop signal to this process is passed on
// to the tool (a `kill` of dedode alone would not reach it): then returns false once the
// tool has ended, whatever its exit status.
bool RunTool(const std::vector<std::string>& argv, const std::string& log) {
  std::string shown;
  for (const std::string& a : argv) shown += (shown.empty() ? "" : " ") + a;
  {
    std::ofstream l(log, std::ios::app);
    l << "$ " << shown << "\n";
  }
  std::cerr << "$ " << shown << "\n";
  const pid_t pid = ::fork();
  if (pid < 0) throw std::runtime_error("cannot start " + argv[0] + ": " + std::strerror(errno));
  if (pid == 0) {
    util::UnblockStopSignals();  // the tool gets SIGINT / SIGTERM as usual
    const int fd = ::open(log.c_str(), O_WRONLY | O_APPEND | O_CREAT, 0644);
    if (fd >= 0) {
      ::dup2(fd, 1);
      ::dup2(fd, 2);
    }
    std::vector<char*> args;
    for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    ::execvp(args[0], args.data());
    std::fprintf(stderr, "cannot run %s: %s\n", args[0], std::strerror(errno));
    ::_exit(127);
  }
  int status = 0;
  bool forwarded = false;
  for (;;) {
    const pid_t r = ::waitpid(pid, &status, WNOHANG);
    if (r == pid || (r < 0 && errno != EINTR)) break;
    if (util::StopRequested() && !forwarded) {
      ::kill(pid, util::StopSignal());
      forwarded = true;
    }
    ::usleep(20000);
  }
  if (forwarded || util::StopRequested()) return false;
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
    const std::string how = WIFEXITED(status) ? "exited with " + std::to_string(WEXITSTATUS(status))
                                              : "was killed by signal " + std::to_string(WTERMSIG(status));
    throw std::runtime_error(argv[0] + " " + (argv.size() > 1 ? argv[1] : "") + " " + how + " (log " + log +
                             (WIFEXITED(status) && WEXITSTATUS(status) == 127
                                  ? "; is Debian's colmap installed? scripts/install_deps.sh"
                                  : "") +
                             "):\n" + Tail(log, 15));
  }
  return true;
}

// sfm's message when a stop signal ended COLMAP's step `step`.
int StoppedInColmap(const std::string& step, const std::string& out) {
  std::cerr << "sfm: stopped by " << util::StopSignalName() << " during colmap " << step << ": " << out
            << "/features.h5, matches.h5 and database.db are kept; run the same command again to resume "
               "(extraction and matching are skipped, COLMAP's steps run again)\n";
  return util::StopExitCode();
}

struct SfmFlags {
  CommonFlags common;
  std::string images, out, colmap = "colmap";
  PairFlags pairs;
  MatchingFlags matcher;
  SteerFlags steer = NoSteererByDefault();  // --steerer none unless named (auto: the descriptor's)
  interop::PairMatchingOptions matching;
  interop::ColmapImportOptions import;
  interop::FolderExtractionOptions folder;
  int min_num_inliers = 15;  // COLMAP's two-view verification threshold
};

int RunSfm(SfmFlags& f) {
  const auto t0 = util::Clock::now();
  const auto since = [&] { return util::SecondsSince(t0); };
  fs::create_directories(f.out);
  const std::string features = (fs::path(f.out) / "features.h5").string();
  const std::string matches = (fs::path(f.out) / "matches.h5").string();
  const std::string pairs_txt = (fs::path(f.out) / "pairs.txt").string();
  const std::string db = (fs::path(f.out) / "database.db").string();
  const std::string log = (fs::path(f.out) / "colmap.log").string();
  const fs::path sparse = fs::path(f.out) / "sparse";

  f.folder.images_dir = f.images;
  f.folder.output = features;
  // The matcher first (resolves the models too), so that bad matcher flags or missing
  // LightGlue weights fail before the extraction, not after it.
  Finalize(f.common);
  const auto matcher =
      MakeMatcherFromFlags(f.matcher, f.common.descriptor, f.common.extractor.device, f.common.download);
  f.matching.steerer = ResolveSteerFlags(f.steer, f.common.descriptor, "sfm");
  f.matching.steering = f.steer.steering;
  f.matching.Check();
  // Names the later steps cannot take are refused now, not after an extraction of hours:
  // COLMAP's pairs list (pairs.txt) is split at blanks.
  const std::vector<std::string> listed = io::ListImages(f.images);
  if (listed.size() < 2)
    throw std::invalid_argument("sfm: needs at least 2 images, found " + std::to_string(listed.size()) + " in '" +
                                f.images + "'");
  std::vector<std::string> names;
  for (const std::string& p : listed) {
    names.push_back(fs::path(p).lexically_relative(f.images).generic_string());
    if (names.back().find_first_of(" \t\r\n") != std::string::npos)
      throw std::invalid_argument("sfm: image name '" + names.back() +
                                  "' contains a blank, which COLMAP's pairs list (pairs.txt) cannot hold; rename it");
  }
  CheckPlannedPairs(f.pairs, names);
  util::StopSignals stop("sfm");  // each stage stops cleanly; COLMAP's tools get the signal passed on
  std::cerr << "[1/5] extract\n";
  const interop::FolderExtractionReport er = RunFolderExtraction(f.common, f.folder, [&](const feature::Extractor& ex) {
    CheckMatchingFits(*matcher, f.matching.steerer, ex.descriptor_dim(), f.common.descriptor, "sfm");
  });
  if (er.stopped) return util::StopExitCode();
  const double t_extract = since();
  std::cerr << "[2/5] match-pairs\n";
  if (f.pairs.pairs_out.empty()) f.pairs.pairs_out = pairs_txt;
  const std::vector<interop::ImagePair> pairs = MakePairs(f.pairs, features);
  if (RunPairMatching(features, pairs, matches, *matcher, f.matching).stopped) return util::StopExitCode();
  const double t_match = since();
  std::cerr << "[3/5] COLMAP database\n";
  f.import.overwrite = true;
  const interop::ColmapImportReport imported =
      interop::ImportToColmap(f.images, features, matches, pairs, db, f.import);
  if (!PrintImport(db, imported)) return util::StopExitCode();
  std::cerr << "[4/5] colmap matches_importer (geometric verification)\n";
  const bool verified = RunTool(
      {f.colmap, "matches_importer", "--database_path", db, "--match_list_path", f.pairs.pairs_out, "--match_type",
       "pairs", "--SiftMatching.use_gpu", "0", "--SiftMatching.max_num_trials", "20000",
       "--SiftMatching.min_inlier_ratio", "0.1", "--SiftMatching.min_num_inliers", std::to_string(f.min_num_inliers)},
      log);
  if (!verified) return StoppedInColmap("matches_importer", f.out);
  const double t_verify = since();
  std::cerr << "[5/5] colmap mapper\n";
  fs::remove_all(sparse);
  fs::create_directories(sparse);
  std::vector<std::string> mapper{f.colmap,       "mapper", "--database_path", db,
                                  "--image_path", f.images, "--output_path",   sparse.string()};
  // Calibrated: COLMAP keeps the intrinsics. Its mapper fixes them for every camera or for
  // none, so a model that covers only some images leaves them all refined (the others start
  // from EXIF or the default focal length and must be refined).
  const bool all_known = !f.import.known_cameras.empty() && imported.known_cameras == imported.images;
  if (!f.import.known_cameras.empty() && !all_known)
    std::cerr << "sfm: --cameras gives the cameras of " << imported.known_cameras << " of " << imported.images
              << " images: the mapper refines every camera's intrinsics (it fixes all or none)\n";
  if (all_known)
    for (const char* opt :
         {"--Mapper.ba_refine_focal_length", "--Mapper.ba_refine_principal_point", "--Mapper.ba_refine_extra_params"})
      mapper.insert(mapper.end(), {opt, "0"});
  try {
    if (!RunTool(mapper, log)) return StoppedInColmap("mapper", f.out);
  } catch (const std::runtime_error& e) {
    // COLMAP 3.8 exits with 1 when it finds no pair to start from; that is an answer about
    // the images, not a failure of the tools.
    if (std::string(e.what()).find("No good initial image pair found") == std::string::npos) throw;
    std::cout << "sfm: COLMAP found no initial image pair: the images do not overlap enough or too few pairs "
                 "were verified (log "
              << log << ")\n";
    return 1;
  }
  const double t_map = since();

  // COLMAP writes one model per connected component (sparse/0, sparse/1, ...): report the
  // largest, convert it to text next to it.
  std::string best;
  io::ColmapModel model;
  for (const auto& e : fs::directory_iterator(sparse)) {
    if (!e.is_directory()) continue;
    io::ColmapModel m = io::ReadColmapModelBinary(e.path().string());
    if (best.empty() || m.images.size() > model.images.size()) {
      best = e.path().string();
      model = std::move(m);
    }
  }
  if (best.empty()) {
    std::cout << "sfm: COLMAP reconstructed nothing (no initial pair found; log " << log << ")\n";
    return 1;
  }
  const std::string txt = best + "-txt";
  fs::create_directories(txt);
  io::WriteColmapModelText(model, txt);
  double track = 0, error = 0;
  for (const auto& [id, p] : model.points3D) {
    track += static_cast<double>(p.track.size());
    error += p.error;
  }
  const double np = std::max<double>(1, static_cast<double>(model.points3D.size()));
  std::cout << "sfm: registered " << model.images.size() << " / " << er.listed << " images, " << model.points3D.size()
            << " 3D points, mean track length " << track / np << ", mean reprojection error " << error / np << " px\n";
  std::cout << "sfm: model " << best << " (binary), " << txt << " (text)\n";
  std::cout << "sfm: time " << util::FormatDuration(since()) << " (extract " << t_extract << " s, match "
            << t_match - t_extract << " s, verify " << t_verify - t_match << " s, map " << t_map - t_verify << " s; "
            << since() / std::max<double>(1, static_cast<double>(er.listed)) << " s/image), peak RSS "
            << util::PeakRssMiB() << " MiB (dedode), " << util::ChildrenPeakRssMiB() << " MiB (colmap)\n";
  return 0;
}

}  // namespace

void RegisterColmap(CLI::App& app, Action* run) {
  auto f = std::make_shared<ColmapFlags>();
  auto* sub = app.add_subcommand("colmap", "Write a COLMAP 3.8 database from features.h5 and matches.h5");
  sub->add_option("--images", f->images, "Image folder (for EXIF focal lengths; optional)");
  sub->add_option("--features", f->features, "features.h5 (dedode extract)")->required();
  sub->add_option("--matches", f->matches, "matches.h5 (dedode match-pairs)")->required();
  sub->add_option("--database", f->database, "COLMAP database to create")->required();
  sub->add_option("--pairs", f->pairs, "Pairs file (default: every pair in the matches file)");
  sub->add_flag("--overwrite", f->options.overwrite, "Replace an existing database");
  AddImportFlags(*sub, f->options);
  sub->callback([run, f] {
    *run = [f] {
      std::vector<interop::ImagePair> pairs;
      if (!f->pairs.empty()) pairs = interop::ReadPairsFile(f->pairs);
      // An empty list would read as "no --pairs" below, i.e. every pair of matches.h5.
      if (!f->pairs.empty() && pairs.empty())
        throw std::invalid_argument("--pairs " + f->pairs + " lists no pairs (leave --pairs out for every pair of " +
                                    f->matches + ")");
      util::StopSignals stop("colmap");
      return PrintImport(f->database,
                         interop::ImportToColmap(f->images, f->features, f->matches, pairs, f->database, f->options))
                 ? 0
                 : util::StopExitCode();
    };
  });

  auto s = std::make_shared<SfmFlags>();
  auto* sfm = app.add_subcommand(
      "sfm", "Structure from motion: extract, match pairs, COLMAP database, colmap matches_importer and mapper");
  sfm->add_option("images", s->images, "Image folder")->required();
  sfm->add_option("--out", s->out, "Output folder (features.h5, matches.h5, pairs.txt, database.db, sparse/)")
      ->required();
  AddCommonFlags(*sfm, s->common, /*descriptor_default=*/true);
  AddPairFlags(*sfm, s->pairs);
  AddMatchingFlags(*sfm, s->matcher);
  AddSteerFlags(*sfm, s->steer,
                "Rotation steerer for rotated image collections: C4, SO2[:order], a steerer file[:order], auto (the "
                "descriptor's: SO2:8 for the bundled S, C4 for B-C4 / G-C4) or none");
  AddImportFlags(*sfm, s->import);
  sfm->add_option("--colmap", s->colmap, "The colmap executable")->capture_default_str();
  sfm->add_option("--min-num-inliers", s->min_num_inliers, "COLMAP's minimum inliers of a verified pair")
      ->capture_default_str();
  sfm->callback([run, s] { *run = [s] { return RunSfm(*s); }; });
}

}  // namespace dedode::exe
