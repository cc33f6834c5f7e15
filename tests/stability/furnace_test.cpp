// The closed furnace at reflectances close to one, where 1 / (1 - rho) amplifies every error:
// what stays bounded, what converges, and what the ambient term does. Also the long-run float
// accumulation of the vulkan backend against the double reference.
#include <gtest/gtest.h>

#include <cmath>

#include "stability_support.h"

namespace radbake::test {
namespace {

// The unit cube. Every face emits E = pi (radiance 1) and reflects rho.
SceneBuilder furnace_scene(double rho) {
  SceneBuilder b;
  const int wall = b.add_material({.name = "furnace", .base_color = {rho, rho, rho}, .emissive = {1, 1, 1}});
  b.add_box_interior({0, 0, 0}, {1, 1, 1}, wall);
  return b;
}

// Nothing occludes anything inside a closed box, so coarse visibility maps do: they only have to
// show the box closed all round (shaders/shot_scale.comp.glsl). At 2 texels per metre (54
// elements) tens of thousands of shots take a second; the ambient test uses 4 (96 elements),
// where the texels next to the edges, whose point-sampled factors are least reciprocal, are a
// smaller share of the area (the ambient answer's RMS error over texels: 1.5% at 2 texels per
// metre, 0.47% at 4, 0.23% at 8, on vulkan at rho 0.99).
const std::vector<std::string> kFurnaceSettings = {"lightmap.resolution=64", "lightmap.texels_per_meter=2", "gpu.batch=32",
                                                   "gpu.visibility_resolution=32", "gpu.max_edge=10"};
const std::vector<std::string> kAmbientFurnaceSettings = {"lightmap.resolution=64", "lightmap.texels_per_meter=4", "gpu.batch=32",
                                                          "gpu.visibility_resolution=32", "gpu.max_edge=10"};

// Float sums on the GPU (per workgroup, Kahan-compensated per texel) against double on the
// reference: how far B may sit above E/(1-rho) and the residual rise from one batch to the next.
double float_tolerance(const std::string& backend) { return backend == "vulkan" ? 1e-4 : 1e-9; }

class FurnaceNearOne : public ValidatedTest<std::tuple<std::string, double>> {};

TEST_P(FurnaceNearOne, StaysBoundedAndTheAmbientTermReachesOnePercent) {
  const auto& [backend, rho] = GetParam();
  const double exitance = kPi, exact = exitance / (1 - rho), tolerance = float_tolerance(backend);
  SteppedBake bake(backend, furnace_scene(rho), kAmbientFurnaceSettings);
  ASSERT_TRUE(bake.shoot_lights());
  const std::size_t elements = bake.elements().size();
  double previous_residual = 1, highest_mean = 0, highest_texel = 0, worst_ambient_mean = 0, final_ambient_rms = 0,
         final_ambient_max = 0;
  std::int64_t residual_rises = 0, ambient_within_from = -1;
  // The reference shoots one texel per iteration, vulkan a batch of 32.
  const std::int64_t max_iterations = backend == "vulkan" ? 400 : 4000;
  for (std::int64_t k = 0; k <= max_iterations; ++k) {
    if (k % 8 == 0) {
      Solution now = bake.state();
      const double mean = area_mean(bake.elements(), now.radiosity);
      highest_mean = std::max(highest_mean, mean);
      for (std::size_t i = 0; i < elements; ++i) highest_texel = std::max(highest_texel, now.radiosity[3 * i]);
      ASSERT_LE(mean, exact * (1 + tolerance)) << "mean B above E/(1-rho) at iteration " << k;
      // The ambient answer (solver.ambient=on) if the bake stopped here: its mean, and texel by texel.
      apply_ambient_correction(now, bake.elements());
      worst_ambient_mean = std::max(worst_ambient_mean, std::abs(area_mean(bake.elements(), now.radiosity) / exact - 1));
      double squares = 0, worst_texel = 0;
      for (std::size_t i = 0; i < elements; ++i) {
        const double e = now.radiosity[3 * i] / exact - 1;
        squares += e * e * bake.elements().area[i];
        worst_texel = std::max(worst_texel, std::abs(e));
      }
      final_ambient_rms = std::sqrt(squares / total_element_area(bake.elements()));
      final_ambient_max = worst_texel;
      if (final_ambient_rms > 0.01) ambient_within_from = -1;
      else if (ambient_within_from < 0) ambient_within_from = k;
    }
    if (k == max_iterations) break;
    bool shot = false;
    ASSERT_TRUE(bake.step(shot));
    ASSERT_TRUE(shot);
    const double residual = bake.residual();
    if (residual > previous_residual * (1 + tolerance)) ++residual_rises;
    previous_residual = residual;
  }
  const Solution final_state = bake.state();
  ASSERT_TRUE(solution_finite(final_state));
  record("iterations", static_cast<double>(bake.iterations()));
  record("shots", static_cast<double>(final_state.last.shots));
  record("final_residual", bake.residual());
  record("highest_mean_over_exact", highest_mean / exact);
  record("highest_texel_over_exact", highest_texel / exact);
  record("residual_rises", static_cast<double>(residual_rises));
  record("lowest_escaped", bake.lowest_escaped());
  record("worst_ambient_mean_error", worst_ambient_mean);
  record("final_ambient_rms_error", final_ambient_rms);
  record("final_ambient_max_error", final_ambient_max);
  record("ambient_rms_within_1pct_from_iteration", static_cast<double>(ambient_within_from));
  record("worst_imbalance", bake.worst_imbalance());
  record("highest_shot_ratio", final_state.conservation.highest_ratio);
  record("lowest_closed_shot_ratio", final_state.conservation.lowest_closed_ratio);

  // Every shot in a closed box is scaled to deliver exactly its power (solver.normalize_shots),
  // so nothing is created or lost: the residual falls at every iteration, the mean never passes
  // the answer, and the ambient term makes the mean exact at every iteration.
  EXPECT_EQ(residual_rises, 0);
  EXPECT_GT(bake.lowest_escaped(), -tolerance);
  EXPECT_EQ(final_state.conservation.closed, final_state.conservation.shots);
  EXPECT_LT(worst_ambient_mean, 1e-4);
  // Texel by texel the point-sampled factors are not reciprocal (A_i F_ij != A_j F_ji next to
  // the box's edges: gathered / most ran from 0.90 to 1.03 before scaling), so the discrete
  // answer is not flat. Measured (tests/stability/README.md): the ambient answer's RMS over
  // texels is within 1% from the start, and its worst texel within 2%.
  EXPECT_GE(ambient_within_from, 0) << "ambient RMS error at the end: " << final_ambient_rms;
  EXPECT_LE(ambient_within_from, max_iterations / 4);
  EXPECT_LT(final_ambient_max, 0.03);
}

INSTANTIATE_TEST_SUITE_P(Backends, FurnaceNearOne, ::testing::Combine(::testing::ValuesIn(kBackends), ::testing::Values(0.99, 0.999)),
                         [](const auto& param_info) {
                           return std::get<0>(param_info.param) + "_rho" + std::to_string(static_cast<int>(std::get<1>(param_info.param) * 1000));
                         });

TEST(FloatAccumulation, HundredThousandGpuShotsMatchTheDoubleReference) {
  // 3125 batches of 32 shooters into the rho = 0.99 furnace, far past convergence: each texel's
  // H and B take 1e5 float additions of ever smaller dH (Kahan-compensated on the GPU). (At
  // 0.999 the bake is still converging after 1e5 shots, and the two backends' different
  // shooting orders, one texel against 32, leave different partial answers.)
  const int batches = 3125;
  SteppedBake reference("reference", furnace_scene(0.99), kFurnaceSettings);
  ASSERT_TRUE(reference.run(1e-12, 100000));
  SteppedBake vulkan("vulkan", furnace_scene(0.99), kFurnaceSettings);
  ASSERT_TRUE(vulkan.shoot_lights());
  for (int k = 0; k < batches; ++k) {
    bool shot = false;
    ASSERT_TRUE(vulkan.step(shot)) << "batch " << k;
    ASSERT_TRUE(shot) << "nothing left to shoot at batch " << k;
  }
  const Solution expected = reference.state(), got = vulkan.state();
  ASSERT_TRUE(solution_finite(got));
  ASSERT_EQ(got.last.shots, 32 * batches);
  double worst_texel = 0;
  for (std::size_t i = 0; i < got.radiosity.size(); ++i)
    worst_texel = std::max(worst_texel, std::abs(got.radiosity[i] / expected.radiosity[i] - 1));
  const double mean = area_mean(vulkan.elements(), got.radiosity) / area_mean(reference.elements(), expected.radiosity) - 1;
  const double absorbed = vulkan.energy().absorbed / reference.energy().absorbed - 1;
  record("reference_shots", static_cast<double>(expected.last.shots));
  record("vulkan_residual", vulkan.residual());
  record("mean_radiosity_difference", mean);
  record("absorbed_difference", absorbed);
  record("worst_texel_difference", worst_texel);
  record("vulkan_worst_imbalance", vulkan.worst_imbalance());
  EXPECT_LT(std::abs(mean), 1e-4);
  EXPECT_LT(std::abs(absorbed), 1e-4);
  EXPECT_LT(worst_texel, 1e-4);
}

}  // namespace
}  // namespace radbake::test
