#include "error_model.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include "settings.h"

namespace radbake {

ErrorEstimate estimate_error(int patch_size, int atlas_resolution, double residual) {
  ErrorEstimate e;
  e.floor = ErrorModel::kFloorPerPatchTexel * patch_size / std::max(atlas_resolution, 1);
  e.residual_term = ErrorModel::kResidualGain * std::max(residual, 0.0);
  e.estimate = std::hypot(e.floor, e.residual_term);
  return e;
}

std::string apply_target_error(Settings& settings, const std::vector<std::string>& explicit_keys) {
  const double target = settings.quality_target_error;
  if (!(target > 0)) return "";
  const auto given = [&](const char* key) { return std::find(explicit_keys.begin(), explicit_keys.end(), key) != explicit_keys.end(); };
  const int res = settings.lightmap_resolution;
  if (!given("solver.patch_size")) {
    int patch = 1;
    while (patch < 8 && estimate_error(patch * 2, res, 0).floor <= target / std::sqrt(2.0)) patch *= 2;
    settings.solver_patch_size = patch;
  }
  const double floor = estimate_error(settings.solver_patch_size, res, 0).floor;
  if (!given("solver.stop_residual")) {
    // What the target leaves for the residual; at least a tenth of the target when the floor
    // alone exceeds it, so an unreachable target still stops.
    const double left = std::sqrt(std::max(target * target - floor * floor, 0.01 * target * target));
    settings.solver_stop_residual = left / ErrorModel::kResidualGain;
  }
  if (!given("gpu.visibility_resolution")) settings.gpu_visibility_resolution = target < 0.02 ? 512 : 256;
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
