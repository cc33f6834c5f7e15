// One bake, in-process: scene -> atlas -> texel elements -> solver -> lightmaps.
#pragma once

#include <filesystem>

#include <nlohmann/json.hpp>

#include "atlas.h"
#include "elements.h"
#include "scene.h"
#include "settings.h"
#include "solver.h"

namespace radbake {

struct BakeTimings {
  double atlas_ms = 0, elements_ms = 0, solve_ms = 0;
};

struct BakeResult {
  Scene scene;
  Settings settings;
  Atlas atlas;
  Elements elements;
  Solution solution;
  BakeTimings timings;
};

// `gpu_context`: the context a vulkan bake runs on (the daemon leases one per bake); null uses
// the process-wide context for settings.gpu_device.
BakeResult bake(Scene scene, const Settings& settings, const ProgressCallback& on_progress = {},
                gpu::Context* gpu_context = nullptr);

// Atlas images: one RGBA float per texel, alpha 1 where an element covers the texel, 0 elsewhere.
std::vector<float> atlas_image(const Elements& elements, const std::vector<double>& per_element_rgb);

nlohmann::json make_report(const BakeResult& result);

// Writes irradiance.exr, radiosity.exr, preview.png, report.json and scene.glb into `dir`
// (created if missing). Each file is written to a temporary name and renamed, so a reader never
// sees a half-written output.
void write_outputs(const BakeResult& result, const std::filesystem::path& dir);

}  // namespace radbake
