// libFuzzer target: any bytes as a GLB or glTF JSON through the loader (issue 19 item 4). The
// loader must refuse what it cannot read with a SceneError and never crash, hang or read out of
// bounds (ASan and UBSan are on in the fuzz build).
#include <cstddef>
#include <cstdint>
#include <span>

#include "scene.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  try {
    const radbake::Scene scene = radbake::load_scene(std::span<const std::uint8_t>(data, size));
    (void)scene;
  } catch (const radbake::SceneError&) {
    // A refusal naming what is wrong: the answer for bad input.
  }
  return 0;
}
