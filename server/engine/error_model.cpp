#include "error_model.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include "settings.h"
#include "solver.h"

namespace radbake {

ErrorEstimate estimate_error(int patch_size, int atlas_resolution, double measure, double gain) {
  ErrorEstimate e;
  e.floor = ErrorModel::kFloorPerPatchTexel * patch_size / std::max(atlas_resolution, 1);
  e.residual_term = gain * std::max(measure, 0.0);
  e.estimate = std::hypot(e.floor, e.residual_term);
  return e;
}

ErrorEstimate estimate_error(const Settings& settings, int atlas_resolution, const Solution& solution) {
  const bool by_charts = settings.solver_stop_chart_residual > 0 && solution.chart_residual >= 0;
  const bool tail = settings.solver_extrapolate && !solution.tail.empty();
  return estimate_error(settings.solver_patch_size, atlas_resolution, by_charts ? solution.chart_residual : solution.last.residual,
                        ErrorModel::gain(by_charts, tail));
}

std::string describe_error_model(const Settings& settings) {
  const bool by_charts = settings.solver_stop_chart_residual > 0;
  char text[256];
  std::snprintf(text, sizeof text, "sqrt((k r)^2 + (c p / resolution)^2), c = %g, r the %s, k = %g%s (docs/accuracy.md)",
                ErrorModel::kFloorPerPatchTexel, by_charts ? "chart residual" : "residual",
                ErrorModel::gain(by_charts, settings.solver_extrapolate), settings.solver_extrapolate ? " with the extrapolated tail" : "");
  return text;
}

std::string apply_target_error(Settings& settings, const std::vector<std::string>& explicit_keys) {
  const double target = settings.quality_target_error;
  if (!(target > 0)) return "";
  const auto given = [&](const char* key) { return std::find(explicit_keys.begin(), explicit_keys.end(), key) != explicit_keys.end(); };
  const int res = settings.lightmap_resolution;
  if (!given("solver.patch_size")) {
    int patch = 1;
    while (patch < 8 && estimate_error(patch * 2, res, 0, 0).floor <= target / std::sqrt(2.0)) patch *= 2;
    settings.solver_patch_size = patch;
  }
  const double floor = estimate_error(settings.solver_patch_size, res, 0, 0).floor;
  if (!given("solver.extrapolate") && !settings.solver_ambient) settings.solver_extrapolate = true;
  // What the target leaves for the residual term; at least a tenth of the target when the floor
  // alone exceeds it, so an unreachable target still stops.
  const double left = std::sqrt(std::max(target * target - floor * floor, 0.01 * target * target));
  if (given("solver.stop_residual")) {
    settings.solver_stop_chart_residual = 0;
  } else if (!given("solver.stop_chart_residual")) {
    settings.solver_stop_chart_residual =
        std::min(left / ErrorModel::gain(true, settings.solver_extrapolate), ErrorModel::kLargestChartResidualStop);
  } else if (settings.solver_stop_chart_residual <= 0) {  // the job turned the chart stop off
    settings.solver_stop_residual = left / ErrorModel::gain(false, settings.solver_extrapolate);
  }
  if (!given("gpu.visibility_resolution")) settings.gpu_visibility_resolution = target < 0.02 ? 512 : 256;
  // Dim shots on half-side maps: on the Cornell box 0.3 points of error for 40% less time at
  // 2 and 5% (docs/performance.md "Maps sized by their shot's power"). Not the default outside
  // target mode: small maps let light out of a box floating over a floor (docs/gpu.md "Map sides").
  if (!given("gpu.visibility_min_resolution"))
    settings.gpu_visibility_min_resolution = std::max(settings.gpu_visibility_resolution / 2, std::min(64, settings.gpu_visibility_resolution));
  if (!given("solver.subdisks")) settings.solver_subdisks = 2;
  if (floor <= target) return "";
  char text[256];
  std::snprintf(text, sizeof text,
                "quality.target_error %.3g is below the error floor %.3g of %d x %d texel shooters at lightmap.resolution %d; "
                "raise lightmap.resolution to at least %d to reach it",
                target, floor, settings.solver_patch_size, settings.solver_patch_size, res,
                static_cast<int>(std::ceil(ErrorModel::kFloorPerPatchTexel * settings.solver_patch_size / target)));
  return text;
}

}  // namespace radbake
