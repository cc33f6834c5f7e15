// The CPU reference: progressive refinement radiosity in double precision with Embree
// visibility. It is the oracle the GPU solver is tested against and the CPU baseline in the
// benchmarks; it favours being simple and exact over being fast.
//
// Each iteration takes the aligned solver.patch_size^2 block of atlas texels with the most unshot
// power (its "selection block") and shoots every element in it, each as itself; the vulkan
// backend's patch, by contrast, is one shooter standing for a chart's texels in the block. Shooting element i (unshot radiosity U_i, area A_i) adds
// to each receiver j
//     dH_j = U_i F(dA_j -> A_i),  F = sum over m x m sub-disks s of a cos(t_j) cos(t_i) / (pi r^2 + a)
// with a = A_i / m^2, when the segment from j to the centre of i is unoccluded; then
// B_j += rho_j dH_j, U_j += rho_j dH_j, and U_i = 0. Lights are shot first, by Lambert's law
// with a shadow ray each.
#pragma once

#include <memory>

#include "solver.h"

namespace radbake {

class ReferenceSolver final : public Solver {
 public:
  // `plan`: which effects to simulate (server/engine/effect_plan.h).
  ReferenceSolver(const Scene& scene, const Elements& elements, const Settings& settings, EffectPlan plan = simulate_everything());
  ~ReferenceSolver() override;

  Solution solve(const ProgressCallback& on_progress) override;
  std::vector<double> current_radiosity() const override;
  Solution snapshot() const override;
  SolverState save_state() const override;
  void restore_state(SolverState state) override;

  // Finer-grained control, for tests.
  void shoot_lights();
  bool shoot_next_block();  // false when no unshot power is left
  EnergyBalance energy() const;  // recomputed from the element arrays
  double residual() const;
  const Solution& state() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The point-to-disk form factor from a differential receiver to one disk of area `disk_area`:
// a cos_receiver cos_shooter / (pi r^2 + a), zero when either cosine is not positive.
inline double point_to_disk(double disk_area, double cos_receiver, double cos_shooter, double r2) {
  if (cos_receiver <= 0 || cos_shooter <= 0) return 0;
  return disk_area * cos_receiver * cos_shooter / (kPi * r2 + disk_area);
}

}  // namespace radbake
