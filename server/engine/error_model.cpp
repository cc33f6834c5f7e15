#include "error_model.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <optional>
#include <vector>

#include "number_text.h"
#include "settings.h"
#include "solver.h"

namespace radbake {

ErrorFloorInputs floor_inputs(const Settings& settings, int atlas_resolution) {
  const int full = settings.gpu_visibility_resolution;
  return {.patch_size = settings.solver_patch_size,
          .emitter_patch_size = settings.emitter_patch_size(),
          .atlas_resolution = atlas_resolution,
          .map_resolution = full,
          .map_min_resolution = settings.gpu_visibility_min_resolution > 0 ? std::min(settings.gpu_visibility_min_resolution, full) : full};
}

ErrorEstimate estimate_error(const ErrorFloorInputs& in, double measure, double gain, double tail_term) {
  ErrorEstimate e;
  const double res = std::max(in.atlas_resolution, 1);
  // m, the maps' mean side: the geometric mean of the full side and the smallest.
  const double m = std::sqrt(std::max(1.0, double(in.map_resolution) * std::max(in.map_min_resolution, 1)));
  e.maps = ErrorModel::kFloorPerSqrtMapPixel / std::sqrt(m);
  e.emitters = ErrorModel::kFloorPerEmitterTexel * in.emitter_patch_size / res;
  e.patches = ErrorModel::kFloorPerPatchTexel * in.patch_size / res;
  e.floor = std::sqrt(e.maps * e.maps + e.emitters * e.emitters + e.patches * e.patches);
  e.tail_term = std::max(tail_term, 0.0);
  e.residual_term = std::max(gain * std::max(measure, 0.0), e.tail_term);
  e.estimate = std::hypot(e.floor, e.residual_term);
  return e;
}

ErrorEstimate estimate_error(const Settings& settings, int atlas_resolution, const Solution& solution) {
  const bool by_charts = settings.solver_stop_chart_residual > 0 && solution.chart_residual >= 0;
  const bool tail = settings.solver_extrapolate && !solution.tail.empty();
  return estimate_error(floor_inputs(settings, atlas_resolution), by_charts ? solution.chart_residual : solution.last.residual,
                        ErrorModel::gain(by_charts, tail), tail ? ErrorModel::tail_term(solution.tail_share, solution.tail_next_bounce) : 0);
}

std::string describe_error_model(const Settings& settings) {
  const bool by_charts = settings.solver_stop_chart_residual > 0;
  char text[480];
  if (settings.solver_extrapolate)
    std::snprintf(text, sizeof text,
                  "sqrt(c_m^2 / m + (c_e q / resolution)^2 + (c p / resolution)^2 + max(k r, f min(1, 2 s) t)^2), c_m = %g, c_e = %g, "
                  "c = %g, m the maps' mean side, q the emitters' patch size, p the patch size, r the %s, k = %g with the extrapolated "
                  "tail, t the tail's share of the answer, s its next bounce's share of the tail, f = %g (docs/accuracy.md)",
                  ErrorModel::kFloorPerSqrtMapPixel, ErrorModel::kFloorPerEmitterTexel, ErrorModel::kFloorPerPatchTexel,
                  by_charts ? "chart residual" : "residual", ErrorModel::gain(by_charts, true), ErrorModel::kTailShareGain);
  else
    std::snprintf(text, sizeof text,
                  "sqrt(c_m^2 / m + (c_e q / resolution)^2 + (c p / resolution)^2 + (k r)^2), c_m = %g, c_e = %g, c = %g, "
                  "m the maps' mean side, q the emitters' patch size, p the patch size, r the %s, k = %g (docs/accuracy.md)",
                  ErrorModel::kFloorPerSqrtMapPixel, ErrorModel::kFloorPerEmitterTexel, ErrorModel::kFloorPerPatchTexel,
                  by_charts ? "chart residual" : "residual", ErrorModel::gain(by_charts, false));
  return text;
}

namespace {

// Dim shots on half-side maps: on the Cornell box 0.3 points of error for 40% less time at 2 and
// 5% (docs/performance.md "Maps sized by their shot's power"). Not the default outside target
// mode: small maps let light out of a box floating over a floor (docs/gpu.md "Map sides").
int half_side(int full) { return std::max(full / 2, std::min(64, full)); }

// The patches' terms fall as 1 / res: the atlas resolution at which the floor of these settings
// comes within 0.95 of the target (where apply_target_error would pick them), or 0 when their maps'
// term alone takes most of it, so that the maps stand in the way.
int resolution_reaching(const ErrorEstimate& floor, int res, double target) {
  const double room = 0.95 * target;
  if (!(floor.maps < 0.8 * target)) return 0;
  return static_cast<int>(std::ceil(std::hypot(floor.emitters, floor.patches) * res / std::sqrt(room * room - floor.maps * floor.maps)));
}

// The smallest full side of 256, 512 and 1024 whose maps' term (shrinking to half) takes at most
// 0.72 of the target, leaving the patches and the residual room; the largest where none does.
// 0.72 keeps the 256-pixel maps at 2% (their term is 1.41%).
int map_side_for(double target) {
  for (int side : {256, 512, 1024}) {
    const ErrorFloorInputs in{.map_resolution = side, .map_min_resolution = half_side(side)};
    if (estimate_error(in, 0, 0).maps <= 0.72 * target) return side;
  }
  return 1024;
}

}  // namespace

std::string apply_target_error(Settings& settings, const std::vector<std::string>& explicit_keys) {
  double target = settings.quality_target_error;
  if (!(target > 0)) return "";
  const auto given = [&](const char* key) { return std::find(explicit_keys.begin(), explicit_keys.end(), key) != explicit_keys.end(); };
  // A preset's target is what its name promises where the atlas allows it; below the atlas's
  // floor it is raised to what the atlas reaches (and says so), where a target the job gives
  // itself stays and warns.
  const bool from_preset = settings.quality != "custom" && !given("quality.target_error");
  const int res = settings.lightmap_resolution;
  if (!given("gpu.visibility_resolution")) settings.gpu_visibility_resolution = map_side_for(target);
  if (!given("gpu.visibility_min_resolution")) settings.gpu_visibility_min_resolution = half_side(settings.gpu_visibility_resolution);
  if (!given("solver.subdisks")) settings.solver_subdisks = 2;
  if (!given("solver.extrapolate") && !settings.solver_ambient) settings.solver_extrapolate = true;
  const double gain = ErrorModel::gain(true, settings.solver_extrapolate);

  // The cheapest pair of patch sizes whose floor leaves the residual term some of the target.
  // With neither reaching it, the finest: it stops at the floor and warns.
  const std::vector<int> sizes = {1, 2, 4, 8};
  const std::vector<int> patches = given("solver.patch_size") ? std::vector<int>{settings.solver_patch_size} : sizes;
  const bool emitters_given = given("solver.emitter_patch_size");
  const std::vector<int> emitter_patches = emitters_given ? std::vector<int>{settings.solver_emitter_patch_size} : sizes;
  const auto inputs = [&](int p, int q) {
    ErrorFloorInputs in = floor_inputs(settings, res);
    in.patch_size = p;
    in.emitter_patch_size = q > 0 ? q : p;
    return in;
  };
  const auto cheapest = [&](double aim) {
    double best_cost = 0;
    std::optional<ErrorFloorInputs> best;
    for (int p : patches)
      for (int q : emitter_patches) {
        if (!emitters_given && q > p) continue;
        const ErrorFloorInputs in = inputs(p, q);
        const double floor = estimate_error(in, 0, 0).floor;
        if (!(floor <= 0.95 * aim)) continue;
        const double r = std::min(std::sqrt(aim * aim - floor * floor) / gain, ErrorModel::kLargestChartResidualStop);
        const double cost = (1.0 / (p * p) + 0.01 / (in.emitter_patch_size * in.emitter_patch_size)) * (1 + std::log(1 / r));
        if (!best || cost < best_cost) best_cost = cost, best = in;
      }
    return best;
  };
  std::optional<ErrorFloorInputs> chosen = cheapest(target);
  std::string raised;
  if (!chosen && from_preset) {
    // The finest settings' floor over 0.8, which leaves the residual term 0.6 of the raised target.
    const ErrorEstimate finest = estimate_error(inputs(patches.front(), emitter_patches.front()), 0, 0);
    const double reachable = finest.floor / 0.8;
    raised = "quality=" + settings.quality + " aims at " + number_text(target, 3) + ", below the error floor " + number_text(finest.floor, 3) +
             " at lightmap.resolution " + std::to_string(res) + "; this bake aims at " + number_text(reachable, 3);
    if (const int needed = resolution_reaching(finest, res, target))
      raised += " (lightmap.resolution " + std::to_string(needed) + " would reach " + number_text(target, 3) + ")";
    target = settings.quality_target_error = reachable;
    chosen = cheapest(target);
  }
  if (!chosen) chosen = inputs(patches.front(), emitter_patches.front());
  settings.solver_patch_size = chosen->patch_size;
  // Emitters at the patch size keep the patches of plain bakes (0: no level of their own).
  if (!emitters_given) settings.solver_emitter_patch_size = chosen->emitter_patch_size == chosen->patch_size ? 0 : chosen->emitter_patch_size;
  const ErrorEstimate floor = estimate_error(*chosen, 0, 0);
  // What the target leaves for the residual term; at least a tenth of the target when the floor
  // alone exceeds it, so an unreachable target still stops.
  const double left = std::sqrt(std::max(target * target - floor.floor * floor.floor, 0.01 * target * target));
  if (given("solver.stop_residual")) {
    settings.solver_stop_chart_residual = 0;
  } else if (!given("solver.stop_chart_residual")) {
    settings.solver_stop_chart_residual = std::min(left / gain, ErrorModel::kLargestChartResidualStop);
  } else if (settings.solver_stop_chart_residual <= 0) {  // the job turned the chart stop off
    settings.solver_stop_residual = left / ErrorModel::gain(false, settings.solver_extrapolate);
  }
  // The tail's term may take what the floor leaves, as k r may: a condition of the chart stop.
  if (!given("solver.stop_tail_error"))
    settings.solver_stop_tail_error = settings.solver_stop_chart_residual > 0 && settings.solver_extrapolate ? left : 0;
  if (!raised.empty()) return raised;
  if (floor.floor <= target) return "";
  // Which term stands in the way: the patches' fall with the atlas resolution, the maps' with
  // their side.
  char text[400];
  if (const int needed = resolution_reaching(floor, res, target)) {
    std::snprintf(text, sizeof text,
                  "quality.target_error %.3g is below the error floor %.3g of %d x %d patch shooters at lightmap.resolution %d "
                  "with %d-pixel visibility maps; raise lightmap.resolution to at least %d to reach it",
                  target, floor.floor, chosen->patch_size, chosen->patch_size, res, chosen->map_resolution, needed);
  } else {
    std::snprintf(text, sizeof text,
                  "quality.target_error %.3g is below the error floor %.3g of %d-pixel visibility maps (%.3g) at lightmap.resolution %d; "
                  "raise gpu.visibility_resolution and gpu.visibility_min_resolution to reach it",
                  target, floor.floor, chosen->map_resolution, floor.maps, res);
  }
  return text;
}

}  // namespace radbake
