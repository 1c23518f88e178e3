// Tests only: the small generated scene (4 views of 200x150, textures from photos/train)
// that the scene generator and sparse model tests share.
#pragma once

#include "dedode/synth/scene_generator.h"
#include "dedode/util/test_util.h"

namespace dedode::test {

inline synth::SceneGeneratorOptions SmallSceneOptions() {
  synth::SceneGeneratorOptions o;
  o.textures_dir = Shared("datasets/photos/train");
  o.num_images = 4;
  o.width = 200;
  o.height = 150;
  o.seed = 5;
  return o;
}

}  // namespace dedode::test
