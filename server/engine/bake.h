// One bake, in-process: scene -> atlas -> texel elements -> solver -> lightmaps.
#pragma once

#include <filesystem>

#include <nlohmann/json.hpp>

#include "atlas.h"
#include "effect_plan.h"
#include "elements.h"
#include "outputs.h"
#include "scene.h"
#include "settings.h"
#include "solver.h"

namespace radbake {

struct BakeTimings {
  double atlas_ms = 0, elements_ms = 0, plan_ms = 0, solver_setup_ms = 0, solve_ms = 0;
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
// A two-sided texel shows the face `stored` (stored_faces, elements.h) marks; without one, its front.
std::vector<float> atlas_image(const Elements& elements, const std::vector<double>& per_element_rgb,
                               const std::vector<std::uint8_t>& stored = {});

nlohmann::json make_report(const BakeResult& result);

// environment.map's sky: the direction of equirectangular map position (u, v) in [0, 1]^2 (u
// across, v down from the top row), glTF's axes: v = 0 is straight up (+y), v = 1/2 the horizon;
// the map's centre column (u = 1/2) looks along -z (a glTF camera's view), u = 3/4 along +x.
Vec3 equirect_direction(double u, double v);
// The map's light as `directions` directional lights on environment=L's Fibonacci sphere, each
// carrying the radiance x solid angle of the map's pixels nearest it (no light is lost; black
// directions are left out). Throws SettingsError (environment.map) for negative or non-finite pixels.
namespace image { struct RgbaImage; }
std::vector<Light> environment_lights(const image::RgbaImage& map, int directions);

}  // namespace radbake
