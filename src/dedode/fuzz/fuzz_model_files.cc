// libFuzzer target: the files `dedode train` and `dedode match` read besides checkpoints
// of the detector and descriptor. The first byte picks the reader: 0 a training config
// (JSON, train/trainer.h ReadTrainerConfig, written back as JSON, then TrainerOptions::Check),
// 1 LightGlue weights
// (models/lightglue.h LoadLightGlue: the released and glue-factory layouts, shapes taken
// from the tensors), 2 a MegaDepth depth map (io/depth_h5.h, the training data's .h5).
#include <cstdint>
#include <stdexcept>
#include <string>

#include "dedode/fuzz/fuzz_input.h"
#include "dedode/io/depth_h5.h"
#include "dedode/models/lightglue.h"
#include "dedode/train/trainer.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const uint8_t which = data[0] % 3;
  const uint8_t* d = data + 1;
  const size_t n = size - 1;
  try {
    switch (which) {
      case 0: {
        const dedode::train::TrainerOptions o =
            dedode::train::ReadTrainerConfig(dedode::fuzz::WriteInput(d, n, "config.json"));
        (void)dedode::train::TrainerConfigJson(o).size();
        o.Check();  // what `dedode train` runs next
        break;
      }
      case 1:
        (void)dedode::models::LoadLightGlue(dedode::fuzz::WriteInput(d, n, "lightglue.pth"))->config().n_layers;
        break;
      case 2:
        (void)dedode::io::ReadDepthH5(dedode::fuzz::WriteInput(d, n, "depth.h5")).total();
        break;
    }
  } catch (const std::exception&) {
  }
  return 0;
}
