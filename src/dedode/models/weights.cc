#include "dedode/models/weights.h"

#include <dlfcn.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <stdexcept>

#include "dedode/model_dirs.h"
#include "dedode/util/errors.h"

namespace dedode::models {

#define DEDODE_STEERERS_URL "https://github.com/georg-bn/rotation-steerers/releases/download/release-2/"

const std::vector<OfficialWeights>& OfficialWeightsList() {
  static const std::vector<OfficialWeights> kList = {
      {"dedode_detector_L_v2.pth", "DeDoDe v2 detector L",
       "https://github.com/Parskatt/DeDoDe/releases/download/v2/dedode_detector_L_v2.pth"},
      {"dedode_detector_L.pth", "DeDoDe v1 detector L",
       "https://github.com/Parskatt/DeDoDe/releases/download/dedode_pretrained_models/dedode_detector_L.pth"},
      {"dedode_descriptor_B.pth", "DeDoDe descriptor B",
       "https://github.com/Parskatt/DeDoDe/releases/download/dedode_pretrained_models/dedode_descriptor_B.pth"},
      {"dedode_descriptor_G.pth", "DeDoDe descriptor G",
       "https://github.com/Parskatt/DeDoDe/releases/download/dedode_pretrained_models/dedode_descriptor_G.pth"},
      {"dinov2_vitl14_pretrain.pth", "DINOv2 ViT-L/14",
       "https://dl.fbaipublicfiles.com/dinov2/dinov2_vitl14/dinov2_vitl14_pretrain.pth"},
      {"vgg19_bn-c79401a0.pth", "torchvision ImageNet VGG19-BN",
       "https://download.pytorch.org/models/vgg19_bn-c79401a0.pth"},
      // Rotation steerers (Bokman et al., CVPR 2024), release-2 of georg-bn/rotation-steerers.
      {"dedode_detector_C4.pth", "C4-steerer DeDoDe detector L (kornia L-C4)",
       DEDODE_STEERERS_URL "dedode_detector_C4.pth"},
      {"dedode_detector_SO2.pth", "SO2-steerer DeDoDe detector L (kornia L-SO2)",
       DEDODE_STEERERS_URL "dedode_detector_SO2.pth"},
      {"B_C4_Perm_descriptor_setting_C.pth", "C4 Perm descriptor B (kornia B-C4)",
       DEDODE_STEERERS_URL "B_C4_Perm_descriptor_setting_C.pth"},
      {"B_SO2_Spread_descriptor_setting_C.pth", "SO2 Spread descriptor B (kornia B-SO2)",
       DEDODE_STEERERS_URL "B_SO2_Spread_descriptor_setting_C.pth"},
      {"G_C4_Perm_descriptor_setting_C.pth", "C4 Perm descriptor G (kornia G-C4)",
       DEDODE_STEERERS_URL "G_C4_Perm_descriptor_setting_C.pth"},
      {"G_SO2_Spread_descriptor_setting_C.pth", "SO2 Spread descriptor G (kornia G-SO2)",
       DEDODE_STEERERS_URL "G_SO2_Spread_descriptor_setting_C.pth"},
      {"B_C4_Perm_steerer_setting_C.pth", "C4 Perm steerer (256 x 256)",
       DEDODE_STEERERS_URL "B_C4_Perm_steerer_setting_C.pth"},
      {"B_SO2_Spread_steerer_setting_B.pth", "SO2 Spread steerer, Lie generator (256 x 256)",
       DEDODE_STEERERS_URL "B_SO2_Spread_steerer_setting_B.pth"},
      {"B_C4_steerer_setting_A.pth", "C4 steerer of setting A (256 x 256)",
       DEDODE_STEERERS_URL "B_C4_steerer_setting_A.pth"},
      // LightGlue trained for the DeDoDe descriptors, released with kornia (feature/lightglue.py).
      {"dedodeb_lightglue.pth", "LightGlue for DeDoDe descriptor B (kornia dedodeb)",
       "https://huggingface.co/kornia/lightglue/resolve/main/dedodeb_lightglue.pth", nullptr,
       "http://cmp.felk.cvut.cz/~mishkdmy/models/dedodeb_lightglue.pth"},
      {"dedodeg_lightglue.pth", "LightGlue for DeDoDe descriptor G (kornia dedodeg)",
       "https://huggingface.co/kornia/lightglue/resolve/main/dedodeg_lightglue.pth", nullptr,
       "http://cmp.felk.cvut.cz/~mishkdmy/models/dedodeg_lightglue.pth"},
  };
  return kList;
}
#undef DEDODE_STEERERS_URL

std::vector<std::string> BundledModelDirs() {
  namespace fs = std::filesystem;
  std::vector<std::string> dirs;
  if (const char* d = std::getenv("DEDODE_MODELS_DIR"); d && *d) dirs.emplace_back(d);
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec && exe.has_parent_path())
    dirs.push_back((exe.parent_path().parent_path() / "share" / "dedode" / "models").string());
  // Relative to the library holding this function (an installed libdedode_core.so used by
  // another program, also when the prefix was moved): the datadir relative to the libdir.
  Dl_info info{};
  if (dladdr(reinterpret_cast<void*>(&BundledModelDirs), &info) && info.dli_fname) {
    const fs::path lib = fs::weakly_canonical(info.dli_fname, ec);
    if (!ec && lib.has_parent_path())
      dirs.push_back((lib.parent_path() / DEDODE_LIBDIR_TO_MODELS_DIR).lexically_normal().string());
  }
#ifdef DEDODE_SOURCE_MODELS_DIR
  dirs.emplace_back(DEDODE_SOURCE_MODELS_DIR);
#endif
#ifdef DEDODE_INSTALL_MODELS_DIR
  dirs.emplace_back(DEDODE_INSTALL_MODELS_DIR);
#endif
  return dirs;
}

namespace {

// <dir>/<name> for each dir, without repeats, in order.
std::vector<std::string> InDirs(const std::vector<std::string>& dirs, const std::string& name) {
  std::vector<std::string> out;
  for (const auto& d : dirs) {
    const std::string c = (std::filesystem::path(d) / name).string();
    if (std::find(out.begin(), out.end(), c) == out.end()) out.push_back(c);
  }
  return out;
}

// The candidates for a bare file name, in search order.
std::vector<std::string> Candidates(const std::string& name) {
  std::vector<std::string> dirs;
  if (const char* d = std::getenv("DEDODE_WEIGHTS_DIR"); d && *d) dirs.emplace_back(d);
  if (const char* h = std::getenv("HOME"); h && *h)
    dirs.push_back((std::filesystem::path(h) / ".cache" / "dedode").string());
  for (const auto& d : BundledModelDirs()) dirs.push_back(d);
  return InDirs(dirs, name);
}

// The first regular file among `candidates`; throws for one that exists but is not a
// regular file (a directory, a broken link target), "" if none exists.
std::string FirstFile(const std::vector<std::string>& candidates) {
  namespace fs = std::filesystem;
  std::error_code ec;
  for (const auto& c : candidates) {
    if (fs::is_regular_file(c, ec)) return c;
    if (fs::exists(fs::symlink_status(c, ec)) && !fs::exists(c, ec))
      throw std::runtime_error(c + ": a symbolic link to a missing file");
    if (fs::exists(c, ec)) throw std::runtime_error(c + ": exists but is not a regular file");
  }
  return "";
}

}  // namespace

std::string FindWeights(const std::string& name) {
  if (std::filesystem::path(name).has_parent_path()) return FirstFile({name});
  return FirstFile(Candidates(name));
}

std::string FindBundledModel(const std::string& name) { return FirstFile(InDirs(BundledModelDirs(), name)); }

std::string ResolveWeights(const std::string& name_or_path) {
  namespace fs = std::filesystem;
  if (name_or_path.empty()) throw std::runtime_error("no weights file given");
  std::error_code ec;
  if (fs::is_regular_file(name_or_path, ec)) return name_or_path;
  if (fs::exists(name_or_path, ec)) throw std::runtime_error(name_or_path + ": exists but is not a regular file");
  std::vector<std::string> searched{name_or_path};
  const fs::path p(name_or_path);
  if (!p.has_parent_path()) {
    for (const auto& c : Candidates(name_or_path)) {
      if (fs::is_regular_file(c, ec)) return c;
      searched.push_back(c);
    }
  }
  std::string msg = "weights file '" + name_or_path + "' not found; searched:";
  for (const auto& s : searched) msg += "\n  " + s;
  for (const auto& w : OfficialWeightsList())
    if (p.filename() == w.file)
      msg += std::string("\nThis is the official ") + w.what + " file; download it from\n  " + w.url +
             (w.mirror ? std::string("\n  (or ") + w.mirror + ")" : std::string()) +
             "\ninto $DEDODE_WEIGHTS_DIR or ~/.cache/dedode/ (or pass --download)";
  throw FileNotFound(msg);
}

}  // namespace dedode::models
