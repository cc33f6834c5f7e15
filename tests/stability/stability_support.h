// Drives either backend one iteration at a time and checks, after every iteration, what must hold
// for any scene however extreme: the energy balance, no energy created, nothing non-finite.
#pragma once

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "gpu_solver.h"
#include "gpu_support.h"
#include "reference_solver.h"

namespace radbake::test {

// The balance emitted = absorbed + unshot + escaped, relative to emitted: the reference sums in
// double; the vulkan backend sums each batch's delivered power in float per workgroup
// (the tolerance of GpuSolverTest.EnergyBalancesAtEveryBatch).
inline double balance_tolerance(const std::string& backend) { return backend == "vulkan" ? 1e-5 : 1e-9; }

// RecordProperty with a readable number (gtest's own overloads take strings and integers).
inline void record(const std::string& key, double value) {
  char text[32];
  std::snprintf(text, sizeof text, "%.6g", value);
  ::testing::Test::RecordProperty(key, text);
}

inline ::testing::AssertionResult all_finite(const std::vector<double>& values, const char* what) {
  for (std::size_t i = 0; i < values.size(); ++i)
    if (!std::isfinite(values[i]))
      return ::testing::AssertionFailure() << what << " of element " << i / 3 << " channel " << i % 3 << " is " << values[i];
  return ::testing::AssertionSuccess();
}

inline ::testing::AssertionResult solution_finite(const Solution& s) {
  if (auto r = all_finite(s.irradiance, "irradiance"); !r) return r;
  if (auto r = all_finite(s.radiosity, "radiosity"); !r) return r;
  return all_finite(s.unshot, "unshot");
}

// One bake, stepped: the scene, atlas and elements it owns, and one solver of either backend.
class SteppedBake {
 public:
  SteppedBake(const std::string& backend, const Scene& scene, std::vector<std::string> settings) : backend_(backend), scene_(scene) {
    settings.push_back("solver.backend=" + backend);
    settings_ = parse_settings(settings);
    atlas_ = build_atlas(scene_, settings_);
    elements_ = build_elements(scene_, atlas_);
    if (backend == "vulkan")
      gpu_ = std::make_unique<GpuSolver>(scene_, elements_, settings_, &validated_context());
    else
      reference_ = std::make_unique<ReferenceSolver>(scene_, elements_, settings_);
  }
  SteppedBake(const std::string& backend, const SceneBuilder& builder, std::vector<std::string> settings)
      : SteppedBake(backend, builder.load(), std::move(settings)) {}
  // The solver keeps references to the scene and elements held here.
  SteppedBake(const SteppedBake&) = delete;
  SteppedBake& operator=(const SteppedBake&) = delete;

  const std::string& backend() const { return backend_; }
  const Scene& scene() const { return scene_; }
  const Settings& settings() const { return settings_; }
  const Elements& elements() const { return elements_; }
  std::int64_t iterations() const { return iterations_; }

  EnergyBalance energy() const { return gpu_ ? gpu_->energy() : reference_->energy(); }
  // Everything read back; on the vulkan backend a copy of the GPU buffers (O(elements)).
  Solution state() const { return gpu_ ? gpu_->state() : reference_->snapshot(); }
  double residual() const {
    const EnergyBalance e = energy();
    return e.injected > 0 ? e.unshot / e.injected : 0;
  }

  // Shoots the lights, then checks the invariants.
  ::testing::AssertionResult shoot_lights() {
    if (gpu_) gpu_->shoot_lights();
    else reference_->shoot_lights();
    return check_invariants();
  }

  // One iteration (a patch on the reference, a batch on vulkan), then the invariants. `shot` is
  // false when nothing unshot was left.
  ::testing::AssertionResult step(bool& shot) {
    shot = gpu_ ? gpu_->shoot_next_batch() : reference_->shoot_next_block();
    if (shot) ++iterations_;
    return check_invariants();
  }

  // Steps until the residual reaches `stop_residual`, `max_iterations` more iterations ran, or
  // nothing unshot is left, checking the invariants at every iteration.
  ::testing::AssertionResult run(double stop_residual, std::int64_t max_iterations) {
    if (auto r = shoot_lights(); !r) return r;
    for (std::int64_t k = 0; k < max_iterations && residual() > stop_residual; ++k) {
      bool shot = false;
      if (auto r = step(shot); !r) return r;
      if (!shot) break;
    }
    return ::testing::AssertionSuccess();
  }

  // The balance to the backend's tolerance, and no energy created: escaped power (the sum over
  // shots of shot - delivered) never below -allowed_gain x emitted. Physically no shot delivers
  // more than it shot, so allowed_gain is 0; set_allowed_gain() documents where the engine's
  // discretisation does (closed boxes: point-sampled receivers, see contact_test.cpp).
  ::testing::AssertionResult check_invariants() {
    const EnergyBalance e = energy();
    const double tolerance = balance_tolerance(backend_) * e.emitted;
    const double imbalance = e.emitted - (e.absorbed + e.unshot + e.escaped + e.unfollowed);
    if (!std::isfinite(e.absorbed) || !std::isfinite(e.unshot) || !std::isfinite(e.escaped))
      return ::testing::AssertionFailure() << "non-finite energy at iteration " << iterations_ << ": absorbed " << e.absorbed
                                           << " unshot " << e.unshot << " escaped " << e.escaped;
    if (!(std::abs(imbalance) <= tolerance))
      return ::testing::AssertionFailure() << "energy imbalance " << imbalance / e.emitted << " of emitted at iteration " << iterations_;
    if (e.escaped < -allowed_gain_ * e.emitted - tolerance)
      return ::testing::AssertionFailure() << "energy created by iteration " << iterations_ << ": escaped is " << e.escaped / e.emitted
                                           << " of emitted";
    lowest_escaped_ = std::min(lowest_escaped_, e.escaped / e.emitted);
    worst_imbalance_ = std::max(worst_imbalance_, std::abs(imbalance) / e.emitted);
    return ::testing::AssertionSuccess();
  }
  void set_allowed_gain(double fraction_of_emitted) { allowed_gain_ = fraction_of_emitted; }
  // The lowest escaped / emitted seen (negative: net energy created by then).
  double lowest_escaped() const { return lowest_escaped_; }

  // The largest |imbalance| / emitted seen by check_invariants().
  double worst_imbalance() const { return worst_imbalance_; }

 private:
  std::string backend_;
  Scene scene_;
  Settings settings_;
  Atlas atlas_;
  Elements elements_;
  std::unique_ptr<ReferenceSolver> reference_;
  std::unique_ptr<GpuSolver> gpu_;
  std::int64_t iterations_ = 0;
  double allowed_gain_ = 0, lowest_escaped_ = 0, worst_imbalance_ = 0;
};

inline double total_element_area(const Elements& elements) {
  double area = 0;
  for (float a : elements.area) area += a;
  return area;
}

// Area-weighted mean of channel 0 of a per-element RGB array.
inline double area_mean(const Elements& elements, const std::vector<double>& rgb) {
  double weighted = 0;
  for (std::size_t i = 0; i < elements.size(); ++i) weighted += rgb[3 * i] * elements.area[i];
  return weighted / total_element_area(elements);
}

inline std::string param_name(const ::testing::TestParamInfo<std::string>& info) { return info.param; }

}  // namespace radbake::test
