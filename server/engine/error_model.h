// The accuracy model behind quality.target_error (docs/accuracy.md "Target error"): the relative
// RMS irradiance error of a bake, estimated from its settings and its residual as
//     error ~= sqrt((k r)^2 + floor^2),  floor = c p / atlas resolution,
// r the residual, p the shooter patch size. The true error follows the residual down to a floor
// that the patch size over the atlas resolution sets (measured with tests/bench/accuracy: on the
// Cornell box at 64 and 128 texels, patch sizes 1 to 8). c and k are those measurements; the
// bench checks the estimate against the true error on every bench scene and docs/accuracy.md
// states how optimistic it was.
#pragma once

#include <string>
#include <vector>

namespace radbake {

struct Settings;

struct ErrorModel {
  static constexpr double kFloorPerPatchTexel = 0.9;  // c
  static constexpr double kResidualGain = 1.2;        // k
};

struct ErrorEstimate {
  double floor = 0;          // the settings' error floor
  double residual_term = 0;  // k r
  double estimate = 0;       // sqrt(floor^2 + (k r)^2)
};

ErrorEstimate estimate_error(int patch_size, int atlas_resolution, double residual);

// The settings quality.target_error picks: the largest patch size whose floor stays within
// target / sqrt 2, the stop residual at which the estimate meets the target, and the visibility
// resolution and sub-disks of the production preset below 2%, of the preview preset above.
// `explicit_keys` holds the keys the job gave itself, which are left alone. Returns a warning
// when the target is below the floor of one-texel shooters at this atlas resolution, else "".
std::string apply_target_error(Settings& settings, const std::vector<std::string>& explicit_keys);

}  // namespace radbake
