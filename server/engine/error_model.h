// The accuracy model behind quality.target_error (docs/accuracy.md "Target error"): the relative
// RMS irradiance error of a bake, estimated from its settings and how far it converged as
//     error ~= sqrt((k r)^2 + floor^2),  floor = c p / atlas resolution,
// p the shooter patch size, r what the stop test measured: the residual, or with
// solver.stop_chart_residual the chart residual (solver.h), and k that measure's gain, smaller
// when the extrapolated tail (solver.extrapolate) fills in the light still to come. The true
// error follows r down to a floor that the patch size over the atlas resolution sets (measured
// with tests/bench/accuracy on the Cornell box at 64 and 128 texels, patch sizes 1 to 8, and the
// gains with tests/bench/run_converge.sh against a converged reference). c and the k are those
// measurements, rounded up; the benches check the estimate against the true error and
// docs/accuracy.md states how optimistic it was.
#pragma once

#include <string>
#include <vector>

namespace radbake {

struct Settings;
struct Solution;

struct ErrorModel {
  static constexpr double kFloorPerPatchTexel = 0.9;  // c
  // k: by the stop test's measure, and whether the tail is added. Measured on the Cornell box at
  // 128 (docs/accuracy.md "Extrapolated tail"): residual alone 0.98-1.0, with the tail 0.24-0.43;
  // chart residual alone 0.20-0.21, with the tail 0.04-0.085.
  static constexpr double kResidualGain = 1.2;
  static constexpr double kResidualGainWithTail = 0.45;
  static constexpr double kChartResidualGain = 0.25;
  static constexpr double kChartResidualGainWithTail = 0.1;
  // The model holds for chart residuals up to about 0.7: stopped at 0.7 the Cornell box at 256
  // was 5.2% off (estimate 7.0%), but at 0.96, where a 10% target put the stop, 15.9% (estimate
  // 10%): early on nearly every chart still holds all it received, and the measure saturates
  // at 1. A target's chart-residual stop is therefore never set above this.
  static constexpr double kLargestChartResidualStop = 0.7;
  static double gain(bool chart_residual, bool tail) {
    return chart_residual ? (tail ? kChartResidualGainWithTail : kChartResidualGain) : (tail ? kResidualGainWithTail : kResidualGain);
  }
};

struct ErrorEstimate {
  double floor = 0;          // the settings' error floor
  double residual_term = 0;  // k r
  double estimate = 0;       // sqrt(floor^2 + (k r)^2)
};

ErrorEstimate estimate_error(int patch_size, int atlas_resolution, double measure, double gain);
// A finished bake's estimate: its settings' floor, and the measure its stop test used with its gain.
ErrorEstimate estimate_error(const Settings& settings, int atlas_resolution, const Solution& solution);
// The model's own description, for report.json.
std::string describe_error_model(const Settings& settings);

// The settings quality.target_error picks: the largest patch size whose floor stays within
// target / sqrt 2, the extrapolated tail, the chart-residual stop at which the estimate meets the
// target (a stop residual the job gives keeps the residual stop), and the visibility resolution
// and sub-disks of the production preset below 2%, of the preview preset above.
// `explicit_keys` holds the keys the job gave itself, which are left alone. Returns a warning
// when the target is below the floor of one-texel shooters at this atlas resolution, else "".
std::string apply_target_error(Settings& settings, const std::vector<std::string>& explicit_keys);

}  // namespace radbake
