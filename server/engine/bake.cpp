#include "bake.h"

#include <chrono>

#include "effect_plan.h"
#include "error_model.h"

namespace radbake {
namespace {

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

BakeResult bake(Scene scene, const Settings& settings, const ProgressCallback& on_progress, gpu::Context* gpu_context,
                const SolverReadyCallback& on_solver_ready) {
  BakeResult result;
  result.scene = std::move(scene);
  result.settings = settings;
  auto t0 = std::chrono::steady_clock::now();
  result.atlas = build_atlas(result.scene, settings);
  result.timings.atlas_ms = ms_since(t0);
  t0 = std::chrono::steady_clock::now();
  result.elements = build_elements(result.scene, result.atlas);
  result.timings.elements_ms = ms_since(t0);
  t0 = std::chrono::steady_clock::now();
  result.plan = plan_effects(result.scene, result.elements, settings);
  result.timings.plan_ms = ms_since(t0);
  t0 = std::chrono::steady_clock::now();
  if (!result.plan.light) {
    // Nothing emits: the answer is zero, known without a solver (or a GPU).
    if (on_solver_ready) on_solver_ready(nullptr, result);
    Solution& s = result.solution;
    s.irradiance.assign(3 * result.elements.size(), 0.0);
    s.radiosity = s.unshot = s.irradiance;
    s.backend = settings.solver_backend;
    s.device = "none: the effect plan found nothing to light";
    s.history.push_back(s.last);
  } else {
    auto solver = make_solver(result.scene, result.elements, settings, gpu_context, result.plan);
    if (on_solver_ready) on_solver_ready(solver.get(), result);
    result.solution = solver->solve(on_progress);
    if (settings.solver_ambient) apply_ambient_correction(result.solution, result.elements);
    if (settings.solver_extrapolate) apply_extrapolated_tail(result.solution, result.elements);
  }
  result.timings.solve_ms = ms_since(t0);
  return result;
}

std::vector<float> atlas_image(const Elements& elements, const std::vector<double>& per_element_rgb) {
  const std::size_t res = static_cast<std::size_t>(elements.atlas_resolution);
  std::vector<float> image(res * res * 4, 0.0f);
  for (std::size_t i = 0; i < elements.size(); ++i) {
    float* px = &image[static_cast<std::size_t>(elements.texel[i]) * 4];
    for (int c = 0; c < 3; ++c) px[c] = static_cast<float>(per_element_rgb[3 * i + c]);
    px[3] = 1.0f;
  }
  return image;
}

nlohmann::json make_report(const BakeResult& r) {
  using nlohmann::json;
  const Solution& s = r.solution;
  json history = json::array();
  // Every iteration up to 4096 entries; beyond that an even stride, always keeping the last.
  const std::size_t n = s.history.size(), stride = n > 4096 ? (n + 4095) / 4096 : 1;
  for (std::size_t i = 0; i < n; ++i)
    if (i % stride == 0 || i + 1 == n)
      history.push_back({{"iteration", s.history[i].iteration}, {"residual", s.history[i].residual},
                         {"elapsed_ms", s.history[i].elapsed_ms}});
  json warnings = r.scene.report.warnings;
  if (!r.settings.target_error_warning.empty()) warnings.push_back(r.settings.target_error_warning);
  const ErrorEstimate estimate = estimate_error(r.settings, static_cast<int>(r.elements.atlas_resolution), s);
  if (r.elements.clipped_triangles > 0)
    warnings.push_back(std::to_string(r.elements.clipped_triangles) + " triangles lie partly outside the [0,1]^2 atlas; " +
                       std::to_string(r.elements.clipped_area) + " m^2 not baked");
  return json{
      {"radbake_version", "0.1.0"},
      {"texels", r.elements.size()},
      {"triangles", r.scene.triangles.size()},
      {"degenerate_triangles_dropped", r.scene.report.degenerate_triangles},
      {"primitives_skipped", r.scene.report.skipped_primitives},
      {"lights", r.scene.lights.size()},
      {"atlas",
       {{"resolution", r.atlas.resolution},
        {"generated", r.atlas.generated},
        {"texels_per_meter", r.atlas.texels_per_meter},
        {"charts", r.atlas.chart_count},
        {"used_fraction", r.atlas.used_fraction}}},
      {"iterations", s.last.iteration},
      {"shots", s.last.shots},
      {"residual", s.last.residual},
      {"stop_reason", to_string(s.stop_reason)},
      {"converged_by", s.converged_by},
      {"chart_residual", s.chart_residual},
      {"elapsed_ms", r.timings.atlas_ms + r.timings.elements_ms + r.timings.plan_ms + r.timings.solve_ms},
      {"timings_ms",
       {{"atlas", r.timings.atlas_ms}, {"elements", r.timings.elements_ms}, {"plan", r.timings.plan_ms}, {"solve", r.timings.solve_ms}}},
      {"effects", r.plan.to_json()},
      {"energy_w",
       {{"emitted", s.energy.emitted},
        {"injected", s.energy.injected},
        {"absorbed", s.energy.absorbed},
        {"unshot", s.energy.unshot},
        {"escaped", s.energy.escaped},
        {"unfollowed", s.energy.unfollowed}}},
      {"solver", {{"backend", s.backend}, {"device", s.device}}},
      {"ambient_w_m2", {s.ambient.x, s.ambient.y, s.ambient.z}},
      // The extrapolated tail (solver.extrapolate): the power it adds, or would add when off.
      {"tail", {{"applied", r.settings.solver_extrapolate && !s.tail.empty()}, {"power_w", s.tail_power}}},
      {"error_estimate",
       {{"target", r.settings.quality_target_error},
        {"estimate", estimate.estimate},
        {"floor", estimate.floor},
        {"residual_term", estimate.residual_term},
        {"model", describe_error_model(r.settings)}}},
      {"conservation",
       {{"shots", s.conservation.shots},
        {"closed", s.conservation.closed},
        {"scaled_down", s.conservation.scaled_down},
        {"scaled_up", s.conservation.scaled_up},
        {"highest_ratio", s.conservation.highest_ratio},
        {"lowest_closed_ratio", s.conservation.lowest_closed_ratio}}},
      {"gpu_pass_ms",
       {{"visibility", s.gpu_passes.visibility_ms},
        {"receivers", s.gpu_passes.receivers_ms},
        {"conservation", s.gpu_passes.conservation_ms},
        {"apply", s.gpu_passes.apply_ms},
        {"selection", s.gpu_passes.selection_ms},
        {"batches", s.gpu_passes.batches}}},
      {"settings", settings_to_json(r.settings)},
      {"warnings", warnings},
      {"history", history},
  };
}

}  // namespace radbake
