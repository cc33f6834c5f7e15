// One bake, in-process: scene -> atlas -> texel elements -> solver -> lightmaps.
#pragma once

#include <filesystem>

#include <nlohmann/json.hpp>

#include "atlas.h"
#include "effect_plan.h"
#include "elements.h"
#include "scene.h"
#include "settings.h"
#include "solver.h"

namespace radbake {

struct BakeTimings {
  double atlas_ms = 0, elements_ms = 0, plan_ms = 0, solve_ms = 0;
};

struct BakeResult {
  Scene scene;
  Settings settings;
  Atlas atlas;
  Elements elements;
  EffectPlan plan;
  Solution solution;
  BakeTimings timings;
  // A bake resumed from a checkpoint (bake_session.h): how many times, and the iteration it last
  // went on from (0 when never resumed).
  struct Resume {
    int times = 0;
    std::int64_t from_iteration = 0;
  } resume;
};

// Called once the effect plan is made and the solver exists, before its first iteration, on the
// bake's thread: lets a caller read the solution so far from its progress callback (previews)
// and use the bake's layout (`so_far`: scene, atlas, elements and plan set; no solution yet).
// `solver` is null when the plan runs none (nothing emits). Both live until bake() returns.
struct BakeResult;
using SolverReadyCallback = std::function<void(const Solver* solver, const BakeResult& so_far)>;

// `gpu_context`: the context a vulkan bake runs on (the daemon leases one per bake); null uses
// the process-wide context for settings.gpu_device.
BakeResult bake(Scene scene, const Settings& settings, const ProgressCallback& on_progress = {},
                gpu::Context* gpu_context = nullptr, const SolverReadyCallback& on_solver_ready = {});

// Atlas images: one RGBA float per texel, alpha 1 where an element covers the texel, 0 elsewhere.
std::vector<float> atlas_image(const Elements& elements, const std::vector<double>& per_element_rgb);

nlohmann::json make_report(const BakeResult& result);

// A preview of the radiosity atlas: box-filtered to at most `max_size` pixels per side
// (covered texels only), then either tone-mapped as preview.png and PNG-encoded, or left linear
// as RGBA half floats (row-major, alpha 1 where covered).
enum class PreviewEncoding { png, rgba16f };
struct PreviewImage {
  int width = 0, height = 0;
  float exposure = 1;  // the tone mapper's scale (png), 1 for half floats
  std::string bytes;
};
// `texel`: Elements::texel of the bake (the atlas texel of each element).
PreviewImage encode_preview(int atlas_resolution, const std::vector<std::uint32_t>& texel, const std::vector<double>& radiosity,
                            int max_size, PreviewEncoding encoding);

// Writes irradiance.exr, radiosity.exr, preview.png, report.json and scene.glb into `dir`
// (created if missing). Each file is written to a temporary name and renamed, so a reader never
// sees a half-written output.
void write_outputs(const BakeResult& result, const std::filesystem::path& dir);

// scene.glb without the lightmap: the triangles, their lightmap UVs (TEXCOORD_1) and the
// materials' factors, known once the atlas is built. The web page draws the live previews on it.
std::string layout_glb(const BakeResult& so_far);

}  // namespace radbake
