// The GPU solver: the paper's progressive refinement radiosity on Vulkan (lavapipe by default).
//
// Irradiance and unshot radiosity live in GPU buffers for the whole bake (the radiosity is
// E + rho H, derived from the irradiance where it is read); each iteration reads back only the
// selection's per-group maxima and the delivered power.
// One iteration is one batch: the K (gpu.batch) brightest shooters, each the brightest element
// of one of the K brightest groups of 256 elements, get a stereographic visibility map each
// (one layer of an array image), then one receiver dispatch gathers all K into every texel, then
// the selection pass ranks the unshot power for the next batch. Lights are shot first, one per
// iteration. docs/gpu.md describes the passes, the visibility bias and the tessellation.
#pragma once

#include <memory>

#include "solver.h"

namespace radbake {

// The side (pixels) of an element shot's visibility map, from its power against the largest
// element shot so far: `full` for the largest, shrinking as the cube root of the ratio down to
// `least` (at most `full`), in steps of 8. A map's visibility error grows like the shot's power
// over its side, its cost like the side squared; for a given sum of errors the cheapest sides
// therefore go as power^(1/3) (docs/performance.md "Maps sized by their shot's power").
std::uint32_t map_side(double power, double largest, std::uint32_t full, std::uint32_t least);

class GpuSolver final : public Solver {
 public:
  // `context` null: a process-wide context for gpu.device (else $RADBAKE_DEVICE, else the best
  // device), created on first use and shared by later bakes.
  // `plan`: which effects to simulate (server/engine/effect_plan.h). `stop` is asked between the
  // uploads and while the patches are grouped (seconds at 16M texels).
  GpuSolver(const Scene& scene, const Elements& elements, const Settings& settings, gpu::Context* context,
            EffectPlan plan = simulate_everything(), const SetupStop& stop = {});
  ~GpuSolver() override;

  Solution solve(const ProgressCallback& on_progress) override;
  std::vector<double> current_radiosity() const override;
  Solution snapshot() const override { return state(); }
  SolverState save_state() const override;
  void restore_state(SolverState state) override;

  // Finer-grained control, for tests.
  void shoot_lights();
  bool shoot_next_batch();        // false when no unshot power is left
  EnergyBalance energy() const;   // absorbed and unshot read back and summed in double
  Solution state() const;         // everything read back

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace radbake
