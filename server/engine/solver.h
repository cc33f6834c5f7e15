// What every radiosity backend produces, and the interface the bake drives.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "effect_plan.h"
#include "elements.h"
#include "scene.h"
#include "settings.h"

namespace radbake {
namespace gpu {
class Context;
}

struct SolverProgress {
  std::int64_t iteration = 0;  // shooter selections so far (patches and lights)
  std::int64_t shots = 0;      // elements and lights shot so far
  double residual = 0;         // unshot power / injected power
  double elapsed_ms = 0;
};

// Power bookkeeping, watts summed over the RGB channels. Invariant at every iteration:
// emitted = absorbed + unshot + escaped + unfollowed (escaped: shot power that reached no
// element; unfollowed: light reflected that a direct-only plan does not follow, sum rho H A).
struct EnergyBalance {
  double emitted = 0;   // emissive surfaces + lights' total output
  double injected = 0;  // emissive surfaces + light that reached an element
  double absorbed = 0;  // sum (1 - rho) H A
  double unshot = 0;    // sum U A
  double escaped = 0;
  double unfollowed = 0;  // effects.interreflection off (docs/effects.md)
};

enum class StopReason { converged, max_iterations, max_seconds, cancelled };
const char* to_string(StopReason reason);

struct Solution {
  // Per element, RGB interleaved (3 x Elements::size()).
  std::vector<double> irradiance;  // H, W/m^2: light arriving
  std::vector<double> radiosity;   // B = E + rho H, W/m^2: light leaving
  std::vector<double> unshot;      // U, W/m^2
  SolverProgress last;
  StopReason stop_reason = StopReason::converged;
  // What ended a converged bake: "chart_residual" (solver.stop_chart_residual), "residual"
  // (solver.stop_residual) or "nothing_unshot"; empty for the other stop reasons.
  std::string converged_by;
  // The stop test's last chart residual (chart_residual()); -1 when the stop test did not use it.
  double chart_residual = -1;
  // The extrapolated tail's RMS over the elements by area against that of the irradiance with
  // the tail added (the three channels summed): how much of the answer is extrapolated; and the
  // share of the tail's power its next bounce carries, s (TailEstimator::measure). Evaluated with
  // the chart residual where solver.stop_tail_error uses them, and by TailEstimator::estimate at
  // the end; 0 without a tail.
  double tail_share = 0;
  double tail_next_bounce = 0;
  // When run_progressive_refinement last evaluated it: at this residual and iteration (-1: not yet).
  double chart_residual_evaluated_residual = -1;
  std::int64_t chart_residual_evaluated_iteration = 0;
  EnergyBalance energy;
  std::vector<SolverProgress> history;  // one entry per iteration
  // GPU time per pass, summed over the bake, from timestamp queries (vulkan backend only).
  struct PassTimes {
    // receivers: the form factors and visibility tests; conservation: shot_scale.comp; apply: shot_apply.comp.
    double visibility_ms = 0, receivers_ms = 0, conservation_ms = 0, apply_ms = 0, selection_ms = 0;
    std::int64_t batches = 0;
    // Shooters per batch: gpu.batch, or fewer where a texel buffer would not hold the batch's
    // factors or maps (gpu_solver.cpp batch_for).
    std::int64_t batch_shooters = 0;
  } gpu_passes;
  // The visibility maps' sides (gpu_solver.cpp map_side; vulkan backend only): each element
  // shot's map shrinks with its power against the largest element shot so far.
  struct MapSides {
    double largest_element_shot_w = 0;  // the reference power, kept so a resumed bake chooses alike
    std::int64_t maps = 0;              // maps rendered
    double side_sum = 0;                // for the mean side
    std::int64_t smallest = 0;          // 0 before any map
  } map_sides;
  std::string backend;
  std::string device;
  // What solver.normalize_shots found and did (docs/gpu.md "Conservation"). Per shot, `gathered`
  // is the receivers' point-sampled sum and `whole` what the shooter sent through the hemisphere;
  // a shot is closed when geometry closes its hemisphere.
  struct Conservation {
    std::int64_t shots = 0, closed = 0, scaled_down = 0, scaled_up = 0;
    double highest_ratio = 0;        // the largest gathered / whole over all shots
    double lowest_closed_ratio = 1;  // the smallest over closed shots
    void record(double gathered, double whole, bool closed_map, double scale);
  } conservation;
  // The ambient term added to every element's irradiance (W/m^2, RGB) when solver.ambient is on;
  // zero otherwise. irradiance and radiosity above include it.
  Vec3 ambient{0, 0, 0};
  // The irradiance still to come (W/m^2, RGB per element, 3 x Elements::size()), extrapolated by
  // TailEstimator; empty until the bake has a window to extrapolate from. Not in `irradiance`:
  // apply_extrapolated_tail adds it for the outputs when solver.extrapolate is on.
  std::vector<double> tail;
  double tail_power = 0;  // sum over elements of tail x area, W (the three channels summed)
};

// Cohen, Chen, Wallace & Greenberg (1988): the light still unshot, spread as if it were evenly
// distributed over the scene and reflected with the area-weighted mean reflectance, added to
// every element for display: ambient = (sum U_i A_i / sum A_i) / (1 - rho_mean) per channel, then
// H_j += ambient, B_j += rho_j ambient. Exact for a uniform closed scene; an overestimate where
// light escapes (open scenes), so solver.ambient is off by default.
void apply_ambient_correction(Solution& solution, const Elements& elements);

// The light a bake has not yet delivered, extrapolated from how the last part of the bake
// delivered it (docs/accuracy.md "Extrapolated tail"). Late in a progressive-refinement bake each
// unit of unshot power that is shot lands in much the same place as the last one did (the
// bounces converge to the transport's dominant mode, as a power iteration does), so over a
// window in which the total unshot power fell from U_a to U_b while the irradiance grew by dH,
// the U_now still unshot is taken to deliver dH U_now / (U_a - U_b). Unlike the ambient term this
// adds light only where the bake's own recent shots reached, so it cannot light a room the
// light never entered, and it needs no assumption of a closed scene: what escaped in the window
// is already missing from dH. Exact for the uniform closed furnace (it gives U / (1 - rho)).
class TailEstimator {
 public:
  // After every iteration, with the total unshot power (W) and a way to read H (3 per element):
  // keeps a checkpoint of H each time the unshot power halves (and at the first call).
  void observe(double unshot, const std::function<std::vector<double>()>& read_irradiance);
  // Fills solution.tail and tail_power from H now, its unshot power `unshot`, and the newest
  // checkpoint whose unshot power is at least 1.5 times `unshot`; leaves them empty without one.
  // Also sets solution.tail_share and tail_next_bounce.
  void estimate(Solution& solution, const Elements& elements, double unshot) const;
  // Solution::tail_share and tail_next_bounce for the irradiance H now (3 per element) and its
  // unshot power, as estimate() would give them. The next bounce's share is the window's fall of
  // the unshot power over the power it delivered: shooting P delivers D and leaves rho D unshot
  // again, so of the tail's U / (1 - rho) its next bounce carries 1 - rho (in the closed furnace
  // exactly; above 1 where light escapes, and then there is no later bounce).
  struct Measures {
    double share = 0, next_bounce = 0;
  };
  Measures measure(const Elements& elements, const std::vector<double>& irradiance, double unshot) const;

  struct Checkpoint {
    double unshot;
    std::vector<double> irradiance;
  };
  // For a bake's checkpoint (SolverState): the estimator's own, the last two, oldest first.
  const std::vector<Checkpoint>& checkpoints() const { return checkpoints_; }
  void restore(std::vector<Checkpoint> checkpoints) { checkpoints_ = std::move(checkpoints); }

 private:
  // The tail for H now (3 per element), empty without a checkpoint to extrapolate from, and its
  // next bounce's share (Measures).
  struct Extrapolation {
    std::vector<double> tail;
    double next_bounce = 0;
  };
  Extrapolation extrapolate(const Elements& elements, const std::vector<double>& irradiance, double unshot) const;
  std::vector<Checkpoint> checkpoints_;
};

// H += tail and B += rho tail for the outputs (solver.extrapolate); no-op without a tail.
void apply_extrapolated_tail(Solution& solution, const Elements& elements);

// When solve() is taken to have started: now, less the time a resumed bake had already spent
// (solution.last.elapsed_ms), so its clock goes on from its checkpoint and solver.max_seconds
// counts the whole bake.
inline std::chrono::steady_clock::time_point solve_start(const Solution& solution) {
  return std::chrono::steady_clock::now() -
         std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double, std::milli>(solution.last.elapsed_ms));
}

// Called after every iteration; return false to stop (the partial solution is kept).
using ProgressCallback = std::function<bool(const SolverProgress&)>;

// A solver's whole state between iterations (checkpoint.h writes it to bytes). Restored into a
// solver made for the same scene and settings, the bake goes on as if it had never stopped.
struct SolverState {
  // The solver's own record: progress, energy, history, conservation, the stop test's schedule;
  // for the reference backend also H, B and U (the GPU backend's live in `buffers`).
  Solution solution;
  std::vector<TailEstimator::Checkpoint> tail;
  std::vector<std::vector<float>> buffers;  // the GPU's per-element buffers, in the backend's own order
};

class Solver {
 public:
  virtual ~Solver() = default;
  // Between iterations (from a progress callback, or after solve() returned on a stop).
  virtual SolverState save_state() const = 0;
  // Before solve(): solve() then goes on from `state` (its lights are already shot).
  virtual void restore_state(SolverState state) = 0;
  virtual Solution solve(const ProgressCallback& on_progress) = 0;
  // B so far, per element RGB interleaved; for previews, from a progress callback (the solver's
  // thread, between iterations).
  virtual std::vector<double> current_radiosity() const = 0;
  // Everything so far (H, B, U, energy), read back; for studies of a bake as it converges.
  virtual Solution snapshot() const = 0;
};

// `context`: the GPU context the vulkan backend runs on; null uses a process-wide one. `stop`:
// asked during a vulkan solver's set-up.
std::unique_ptr<Solver> make_solver(const Scene& scene, const Elements& elements, const Settings& settings,
                                    gpu::Context* context = nullptr, const EffectPlan& plan = simulate_everything(),
                                    const SetupStop& stop = {});

// The stop test of solver.stop_chart_residual: the residual of each chart (a surface of the atlas)
// on its own, the share of its radiosity power it has not shot yet over 1 - rho for the bounces
// that share will still make (so a furnace of rho 0.999 is not called done early), capped at 1,
// RMS over the charts with any radiosity, weighted by area. Every surface counts alike however
// dim, so a sunlit roof that dominates the injected power cannot hide an under-bounced room, as
// it does from the residual. (Texel by texel the measure would not fall: with patches, dim texels
// under a block are never shot while their neighbours' light is long delivered.) `unshot` and
// `radiosity`: 3 per element.
double chart_residual(const Elements& elements, const std::vector<double>& unshot, const std::vector<double>& radiosity);

// What the chart-residual stop reads from a solver's buffers.
struct ChartStopMeasures {
  double chart_residual = 1;
  double tail_share = 0, tail_next_bounce = 0;  // Solution::tail_share, tail_next_bounce
};
// Both backends' measures from their H, U and B now (3 per element) and total unshot power; the
// tail's only where solver.stop_tail_error uses them (else 0).
ChartStopMeasures chart_stop_measures(const Settings& settings, const Elements& elements, const TailEstimator& tail,
                                      const std::vector<double>& irradiance, const std::vector<double>& unshot,
                                      const std::vector<double>& radiosity, double unshot_power);

// The loop every backend runs after shooting its lights: shoot until the bake has converged, a
// budget (solver.max_iterations, solver.max_seconds) runs out, nothing unshot is left, or
// `on_progress` returns false. Converged means: with solver.stop_chart_residual > 0, the chart
// residual (`measure_now`, which reads the GPU's buffers: evaluated when the residual has fallen
// by a tenth since the last time, or 16 iterations on) has fallen to it and, with
// solver.stop_tail_error > 0, the tail's error term (ErrorModel::tail_term) to that; else the
// residual to solver.stop_residual. Sets solution.stop_reason, converged_by, chart_residual,
// tail_share and tail_next_bounce; solution.last is the solver's own progress record.
void run_progressive_refinement(const Settings& settings, Solution& solution, const std::function<double()>& residual,
                                const std::function<ChartStopMeasures()>& measure_now, const std::function<bool()>& shoot_next,
                                const ProgressCallback& on_progress);

// Sub-disks per side for receivers closer than two shooter widths (docs/elements.md).
constexpr int kNearFieldSubdisks = 8;

// Visibility is tested this far in front of surfaces, so a surface does not occlude itself:
// well below a texel, well above float rounding. Both solvers hand the float hardware (Embree,
// the GPU) positions relative to the centre of the scene's bounds, so rounding is relative to
// the scene's size wherever the scene sits, and so is the offset.
double surface_offset(const Scene& scene);

// Lights, shared by the backends: the glTF spot falloff (smoothstep-free, squared linear ramp
// between the cone angles) and a point or spot light's output per unit intensity (sr).
// Directional lights have no finite output; theirs is counted as what reaches the scene.
double spot_attenuation(const Light& light, double cos_angle);
// solver.normalize_shots (docs/gpu.md "Conservation"): the factor a shot's receivers are scaled
// by, given what they gathered, what the shooter sends through the hemisphere (`whole`, same
// unit), and whether geometry closes it. The GPU computes the same in shaders/shot_scale.comp.glsl.
double shot_scale(double gathered, double whole, bool closed, bool normalize);
double light_solid_angle_weight(const Light& light);

// The balance before anything is shot, the same for every backend: emitted is the surfaces'
// exitance plus the point and spot lights' output; injected the surfaces' exitance, less that of
// the emitters the effect plan does not shoot (it escapes at once).
EnergyBalance starting_energy(const Scene& scene, const Elements& elements, const EffectPlan& plan);

}  // namespace radbake
