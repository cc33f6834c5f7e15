// The extrapolated tail (TailEstimator, solver.h; solver.extrapolate): what it must do on any
// scene, on both backends. It turns an early, unfinished bake of a closed furnace into nearly the
// converged answer, it is never negative nor non-finite, and it adds no light where the bake's
// own shots never reached (where Cohen's ambient term does).
#include <gtest/gtest.h>

#include <cmath>

#include "stability_support.h"

namespace radbake::test {
namespace {

const std::vector<std::string> kSmallBox = {"lightmap.resolution=64", "lightmap.texels_per_meter=4", "gpu.batch=32",
                                            "gpu.visibility_resolution=32", "gpu.max_edge=10"};

class Tail : public ValidatedTest<std::string> {};

// The unit cube, every face emitting E = pi and reflecting 0.9: H = E / (1 - rho) = 10 pi per
// channel once converged, and a bake stopped at residual r has delivered only about 1 - r of it.
TEST_P(Tail, MakesAnEarlyFurnaceBakeNearlyConverged) {
  const double rho = 0.9, exact = kPi / (1 - rho);
  SceneBuilder b;
  const int wall = b.add_material({.name = "furnace", .base_color = {rho, rho, rho}, .emissive = {1, 1, 1}});
  b.add_box_interior({0, 0, 0}, {1, 1, 1}, wall);
  SteppedBake bake(GetParam(), b, kSmallBox);
  ASSERT_TRUE(bake.run(0.3, 100000));
  Solution now = bake.state();
  ASSERT_EQ(now.tail.size(), now.irradiance.size()) << "no window to extrapolate from at residual " << bake.residual();
  const double raw_mean = area_mean(bake.elements(), now.irradiance);
  ASSERT_TRUE(all_finite(now.tail, "tail"));
  for (double t : now.tail) ASSERT_GE(t, 0);
  apply_extrapolated_tail(now, bake.elements());
  const double mean = area_mean(bake.elements(), now.irradiance);
  double squares = 0;
  for (std::size_t i = 0; i < bake.elements().size(); ++i) {
    const double e = now.irradiance[3 * i] / exact - 1;
    squares += e * e * bake.elements().area[i];
  }
  const double rms = std::sqrt(squares / total_element_area(bake.elements()));
  record("residual", bake.residual());
  record("raw_mean_error", raw_mean / exact - 1);
  record("tail_mean_error", mean / exact - 1);
  record("tail_rms_error", rms);
  // Without the tail the mean is short by the residual (30%); with it the mean is exact (measured
  // 2e-7 off on both backends: in the uniform furnace the extrapolation is the closed form), and
  // texel by texel 1.5% (reference) and 1.8% (vulkan) RMS, the discrete answer's own unevenness
  // next to the edges (furnace_test.cpp).
  EXPECT_LT(raw_mean / exact, 0.8);
  EXPECT_NEAR(mean / exact, 1, 1e-4);
  EXPECT_LT(rms, 0.03);
}

// Two closed rooms side by side; only the left one has a lamp (an emissive ceiling tile). No shot
// reaches the right room, so its tail is zero, texel for texel, while the ambient term, which
// spreads the unshot power evenly, lights it.
TEST_P(Tail, AddsNoLightWhereNoShotReached) {
  SceneBuilder b;
  const int grey = b.add_material({.name = "grey", .base_color = {0.7, 0.7, 0.7}});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {4, 4, 4}});
  b.add_box_interior({0, 0, 0}, {2, 2, 2}, grey);
  b.add_quad({0.8, 1.99, 0.8}, {0, 0, 0.4}, {0.4, 0, 0}, lamp);  // facing down
  b.add_box_interior({3, 0, 0}, {5, 2, 2}, grey);
  std::vector<std::string> settings = kSmallBox;
  settings.push_back("gpu.visibility_resolution=256");  // walls seen edge-on need the default maps
  SteppedBake bake(GetParam(), b, settings);
  ASSERT_TRUE(bake.run(0.05, 100000));
  Solution now = bake.state();
  ASSERT_EQ(now.tail.size(), now.irradiance.size());
  const Elements& e = bake.elements();
  double lit_room_tail = 0, lit_room_area = 0, dark_room_tail = 0;
  std::size_t dark_texels = 0;
  for (std::size_t i = 0; i < e.size(); ++i) {
    const double tail = now.tail[3 * i] + now.tail[3 * i + 1] + now.tail[3 * i + 2];
    if (e.position_x[i] > 2.5) {
      ++dark_texels;
      dark_room_tail = std::max(dark_room_tail, tail);
    } else {
      lit_room_tail += tail * e.area[i];
      lit_room_area += e.area[i];
    }
  }
  ASSERT_GT(dark_texels, 0u);
  ASSERT_GT(lit_room_tail, 0);
  EXPECT_LE(lit_room_tail, now.tail_power * (1 + 1e-9));
  // Zero on both (measured). The tail extrapolates what the shots did, so a leak would show here:
  // with 32-pixel maps the vulkan backend lets walls seen edge-on through (the dark room's
  // largest tail was then 0.7% of the lit room's mean), hence the default 256 above.
  const double lit_mean = lit_room_tail / lit_room_area;
  record("dark_room_tail_over_lit_mean", dark_room_tail / lit_mean);
  if (GetParam() == "reference") {
    EXPECT_EQ(dark_room_tail, 0);
  }
  EXPECT_LE(dark_room_tail, 1e-6 * lit_mean);
  Solution with_ambient = now;
  apply_ambient_correction(with_ambient, e);
  EXPECT_GT(3 * with_ambient.ambient.x, 0.1 * lit_mean) << "the ambient term, for contrast, lights the dark room too";
}

// A direct-only bake (effects.interreflection=off) has nothing unshot once its lights have shot,
// so its window is 0 to 0: the tail must be nothing, not 0 / 0. Found on a Blender export (a
// point light over a floor) whose irradiance.exr came out black with the tail on. Under a point
// light of I W/sr at height h, the floor beneath it gets I / h^2.
TEST_P(Tail, ADirectOnlyBakeHasNoTail) {
  SceneBuilder b;
  const int grey = b.add_material({.name = "grey", .base_color = {0.8, 0.8, 0.8}});
  b.add_quad({-2, 0, -2}, {0, 0, 4}, {4, 0, 0}, grey);  // facing up
  b.add_light({.type = "point", .intensity = 10, .position = {0, 2, 0}});
  const std::vector<std::string> settings = {"quality=custom", "lightmap.resolution=64", "lightmap.texels_per_meter=8",
                                             "effects.interreflection=off", "solver.backend=" + GetParam()};
  const auto run = [&](const char* tail) {
    std::vector<std::string> s = settings;
    s.push_back(tail);
    return bake(b.load(), parse_settings(s), {}, GetParam() == "vulkan" ? &validated_context() : nullptr);
  };
  const BakeResult with_tail = run("solver.extrapolate=on"), without = run("solver.extrapolate=off");
  EXPECT_TRUE(with_tail.solution.tail.empty());
  ASSERT_EQ(with_tail.solution.irradiance.size(), without.solution.irradiance.size());
  double centre = 0, nearest = 1e9;
  for (std::size_t i = 0; i < with_tail.elements.size(); ++i) {
    ASSERT_TRUE(std::isfinite(with_tail.solution.irradiance[3 * i])) << "texel " << i;
    EXPECT_EQ(with_tail.solution.irradiance[3 * i], without.solution.irradiance[3 * i]) << "texel " << i;
    const double d = std::hypot(with_tail.elements.position_x[i], with_tail.elements.position_z[i]);
    if (d < nearest) nearest = d, centre = with_tail.solution.irradiance[3 * i];
  }
  EXPECT_NEAR(centre, 10.0 / 4.0, 0.02 * 10.0 / 4.0) << "the texel under the light, " << nearest << " m off centre";
}

INSTANTIATE_TEST_SUITE_P(Backends, Tail, ::testing::ValuesIn(kBackends), [](const auto& param_info) { return param_info.param; });

}  // namespace
}  // namespace radbake::test
