// The accuracy model behind quality.target_error (docs/accuracy.md "Target error"): the relative
// RMS irradiance error of a bake, estimated from its settings and how far it converged as
//     error^2 ~= c_m^2 / m + (c_e q / res)^2 + (c p / res)^2 + max(k r, f min(1, 2 s) t)^2,
// res the atlas resolution, p the shooter patch size, q the emitting texels' patch size
// (solver.emitter_patch_size), m the visibility maps' side (the geometric mean of the full side
// and the side dim shots may shrink to), r what the stop test measured: the residual, or with
// solver.stop_chart_residual the chart residual (solver.h), and k that measure's gain, smaller
// when the extrapolated tail (solver.extrapolate) fills in the light still to come; and where the
// tail is added, t its share of the answer and s the share of it its next bounce carries
// (Solution::tail_share, tail_next_bounce), f the share of the tail that is wrong texel by texel
// where s is 1/2 (tail_term). The first three terms are the floor that no number of shots
// removes. The maps' term falls as 1 / sqrt(m), not 1 / m: their error lies in bands along
// shadow edges as wide as a pixel, whose share of the texels goes as 1 / m, and an RMS over them
// as its square root. The constants were fitted with
// tests/bench/run_target_fit.sh: the Cornell box at 256 x 256 converging at nine pairs (p, q),
// against the independent Cycles reference (tests/bench/reference/). The gains without the tail
// or with the residual stop were measured at 128 with tests/bench/run_converge.sh.
#pragma once

#include <algorithm>
#include <string>
#include <vector>

namespace radbake {

struct Settings;
struct Solution;

struct ErrorModel {
  // The fit over 102 read-backs with chart residual <= 0.7 (docs/accuracy/target_fit.csv, maps
  // of 256 shrinking to 128) gave a maps' term of 1.33%, c_e = 0.60, c = 0.32, k = 0.068; k is
  // rounded up. c_m = 0.19 puts the maps' term at 1.41% there, and it also holds with 512-pixel
  // maps (four bakes, docs/accuracy.md "Target error"), where a 1 / m term was optimistic.
  static constexpr double kFloorPerSqrtMapPixel = 0.19;    // c_m
  static constexpr double kFloorPerEmitterTexel = 0.6;     // c_e
  static constexpr double kFloorPerPatchTexel = 0.32;      // c
  // k: by the stop test's measure, and whether the tail is added. Measured on the Cornell box at
  // 128 (docs/accuracy.md "Extrapolated tail"): residual alone 0.98-1.0, with the tail 0.24-0.43;
  // chart residual alone 0.20-0.21; with the tail 0.068 at 256 (the fit above).
  static constexpr double kResidualGain = 1.2;
  static constexpr double kResidualGainWithTail = 0.45;
  static constexpr double kChartResidualGain = 0.25;
  static constexpr double kChartResidualGainWithTail = 0.08;
  // The model holds for chart residuals up to about 0.7: stopped at 0.7 the Cornell box at 256
  // was 5.2% off (estimate 7.0%), but at 0.96, where a 10% target put the stop, 15.9% (estimate
  // 10%): early on nearly every chart still holds all it received, and the measure saturates
  // at 1. A target's chart-residual stop is therefore never set above this.
  static constexpr double kLargestChartResidualStop = 0.7;
  // f: the tail is exact in the mean in a closed scene but not texel by texel. Where many equal
  // emitters are still being swept (the furnace of rho 0.5, docs/accuracy.md "Target error") its
  // pattern is the last window's, and k r alone was optimistic by 1.27: the residual part of the
  // true error there was 0.30 of t at a 5% target and 0.22 at 2%, with s = 1 - rho = 0.5; on the
  // Cornell box (s 0.57) 0.24 to 0.44 of t, where k r was the larger; on the open plates (s 5)
  // at most 0.16. Rounded up, as k is.
  static constexpr double kTailShareGain = 0.35;
  // The wrong part of the tail is its next bounce: each later bounce evens the pattern out (the
  // furnace of rho 0.9, s 0.1, was within its floor with k r alone). So f shrinks with s below
  // the 1/2 it was measured at, and is never taken above it, since where light escapes (s > 1)
  // it was measured smaller.
  static constexpr double kTailNextBounceMeasured = 0.5;
  // The tail's term of the estimate, f min(1, s / 0.5) t.
  static double tail_term(double share, double next_bounce) {
    return kTailShareGain * std::min(1.0, std::max(next_bounce, 0.0) / kTailNextBounceMeasured) * std::max(share, 0.0);
  }
  static double gain(bool chart_residual, bool tail) {
    return chart_residual ? (tail ? kChartResidualGainWithTail : kChartResidualGain) : (tail ? kResidualGainWithTail : kResidualGain);
  }
};

// The settings the floor depends on.
struct ErrorFloorInputs {
  int patch_size = 1, emitter_patch_size = 1;  // the emitter's resolved: solver.emitter_patch_size, or p where 0
  int atlas_resolution = 1;
  int map_resolution = 256, map_min_resolution = 256;  // the min resolved: the full side where 0
};
ErrorFloorInputs floor_inputs(const Settings& settings, int atlas_resolution);

struct ErrorEstimate {
  double maps = 0, emitters = 0, patches = 0;  // the floor's terms
  double floor = 0;          // the settings' error floor, their root sum of squares
  double residual_term = 0;  // max(k r, tail_term)
  double tail_term = 0;      // ErrorModel::tail_term (0 without the tail added)
  double estimate = 0;       // sqrt(floor^2 + residual_term^2)
};

// `tail_term`: ErrorModel::tail_term where the tail is added to the answer, else 0.
ErrorEstimate estimate_error(const ErrorFloorInputs& inputs, double measure, double gain, double tail_term = 0);
// A finished bake's estimate: its settings' floor, and the measure its stop test used with its gain.
ErrorEstimate estimate_error(const Settings& settings, int atlas_resolution, const Solution& solution);
// The model's own description, for report.json.
std::string describe_error_model(const Settings& settings);

// The settings quality.target_error picks: visibility maps of the smallest full side of 256, 512
// and 1024 whose term, shrinking to half the side, takes at most 0.72 of the target (256 at 2%,
// 512 at 1.5%, 1024 at 1%), with m = 2; the extrapolated tail; the pair of patch sizes (p, q) of
// the cheapest bake whose floor stays within 0.95 of the target, by a cost of
// (1 / p^2 + 0.01 / q^2) (1 + ln(1 / r)) (shots per sweep, emitters taken as 1% of the texels,
// and sweeps to bring the chart residual to r); and the chart-residual stop r and the tail-error
// stop at which the estimate meets the target (a stop residual the job gives keeps the
// residual stop).
// `explicit_keys` holds the keys the job gave itself, which are left alone. Returns a warning
// when the target is below the floor of one-texel shooters at this atlas resolution, else "". A
// preset's target (settings.quality, with no quality.target_error of the job's own) is instead
// raised to 1.25 times that floor, and the warning says so.
std::string apply_target_error(Settings& settings, const std::vector<std::string>& explicit_keys);

}  // namespace radbake
