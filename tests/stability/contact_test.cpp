// Receivers that touch their shooter, surfaces that overlap or cut through each other, and a
// closed wall between a light and the outside: the near field, where the form-factor kernel
// and the visibility offsets are tested hardest.
#include <gtest/gtest.h>

#include <cmath>

#include "stability_support.h"

namespace radbake::test {
namespace {

// The five outer faces of a box standing on y = lo.y (no bottom), facing outward.
void add_box_exterior(SceneBuilder& b, Vec3 lo, Vec3 hi, int material) {
  const Vec3 d = hi - lo;
  const Vec3 ex{d.x, 0, 0}, ey{0, d.y, 0}, ez{0, 0, d.z};
  b.add_quad(lo + ey, ez, ex, material);       // top, normal +y
  b.add_quad(lo, ey, ex, material);            // z = lo, normal -z
  b.add_quad(lo + ez, ex, ey, material);       // z = hi, normal +z
  b.add_quad(lo, ez, ey, material);            // x = lo, normal -x
  b.add_quad(lo + ex, ey, ez, material);       // x = hi, normal +x
}

struct ShotSums {
  double lowest = 1, highest = 0;
  int above_one = 0, shots = 0;
  double highest_irradiance = 0;  // over every element, after the last shot
};

// Black receivers and black emitters: each iteration's delivered power is its absorbed power, so
// delivered / shot is the shot's form-factor sum. The vulkan backend runs gpu.batch=1 for it.
ShotSums per_shot_sums(SteppedBake& bake) {
  ShotSums sums;
  EXPECT_TRUE(bake.shoot_lights());
  EnergyBalance before = bake.energy();
  for (bool shot = true; shot;) {
    EXPECT_TRUE(bake.step(shot));
    if (::testing::Test::HasFailure() || !shot) break;
    const EnergyBalance after = bake.energy();
    const double power = before.unshot - after.unshot, delivered = after.absorbed - before.absorbed;
    if (power > 0) {
      const double sum = delivered / power;
      sums.lowest = std::min(sums.lowest, sum), sums.highest = std::max(sums.highest, sum);
      sums.above_one += sum > 1 + balance_tolerance(bake.backend()) ? 1 : 0;
      ++sums.shots;
    }
    before = after;
  }
  const Solution s = bake.state();
  EXPECT_TRUE(solution_finite(s));
  for (std::size_t i = 0; i < bake.elements().size(); ++i) sums.highest_irradiance = std::max(sums.highest_irradiance, s.irradiance[3 * i]);
  return sums;
}

class Contact : public BackendTest {};

TEST_P(Contact, ClosedBoxPerShotFormFactorSums) {
  // A black furnace at 4 texels/m: every shot must deliver exactly its power. The point-sampled
  // receivers alone gather 0.898 (corner shooters) to 1.0255 (interior texels) of a shot, at 4, 8
  // and 16 texels/m alike (1.0255, 1.0202, 1.0195; for the interior floor texel (0.25, 0, 0.25)
  // the adjacent walls get 0.3013 each against 0.2909 by fine quadrature), so each closed shot is
  // scaled to its power (solver.normalize_shots, docs/gpu.md "Conservation"). With it off, the
  // sums are those of the kernel, as measured here too.
  SceneBuilder b;
  const int wall = b.add_material({.name = "black_emitter", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}});
  b.add_box_interior({0, 0, 0}, {1, 1, 1}, wall);
  const std::vector<std::string> settings = {"lightmap.resolution=64", "lightmap.texels_per_meter=4", "gpu.batch=1",
                                             "gpu.visibility_resolution=32", "gpu.max_edge=10"};
  {
    std::vector<std::string> raw = settings;
    raw.push_back("solver.normalize_shots=off");
    SteppedBake kernel(backend(), b, raw);
    kernel.set_allowed_gain(0.03);
    const ShotSums sums = per_shot_sums(kernel);
    record("kernel_lowest_sum", sums.lowest);
    record("kernel_highest_sum", sums.highest);
    EXPECT_GE(sums.lowest, 0.85);
    EXPECT_LE(sums.highest, 1.03);
    EXPECT_GT(sums.above_one, 0);
  }
  SteppedBake bake(backend(), b, settings);
  const ShotSums sums = per_shot_sums(bake);
  record("lowest_sum", sums.lowest);
  record("highest_sum", sums.highest);
  record("shots_above_one", sums.above_one);
  EXPECT_EQ(sums.shots, 150);
  EXPECT_NEAR(sums.lowest, 1, balance_tolerance(backend()));
  EXPECT_NEAR(sums.highest, 1, balance_tolerance(backend()));
  EXPECT_EQ(sums.above_one, 0);
  EXPECT_EQ(bake.state().conservation.closed, 150);
}

TEST_P(Contact, WallMeetingTheFloorGetsNoMoreThanTheEmitterGives) {
  // An emitting wall (exitance M = pi, black) standing on a black floor, sharing an edge. A
  // differential floor patch at the edge sees the wall fill half its hemisphere's projected
  // solid angle: H <= M / 2 at the edge, less further out; no shot may deliver more than it
  // shot.
  SceneBuilder b;
  const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}});
  const int black = b.add_material({.name = "black", .base_color = {0, 0, 0}});
  b.add_quad({0, 0, 0}, {0, 1, 0}, {0, 0, 1}, lamp);   // x = 0, facing +x
  b.add_quad({0, 0, 0}, {0, 0, 1}, {1, 0, 0}, black);  // y = 0, facing +y
  SteppedBake bake(backend(), b, {"lightmap.resolution=64", "lightmap.texels_per_meter=16", "gpu.batch=1", "solver.patch_size=1"});
  const ShotSums sums = per_shot_sums(bake);
  const double exitance = kPi;
  record("highest_sum", sums.highest);
  record("highest_irradiance_over_exitance", sums.highest_irradiance / exitance);
  EXPECT_LE(sums.highest, 1);
  EXPECT_LE(sums.highest_irradiance, 0.5 * exitance);
}

TEST_P(Contact, BoxStandingOnAnEmittingFloor) {
  // A black box on an emitting black floor: its sides meet the floor at right angles, so their
  // lowest texels see the floor fill half their hemisphere: H <= M / 2 there, and no more than M
  // anywhere.
  SceneBuilder b;
  const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}});
  const int black = b.add_material({.name = "black", .base_color = {0, 0, 0}});
  b.add_quad({-1, 0, -1}, {0, 0, 2}, {2, 0, 0}, lamp);
  add_box_exterior(b, {-0.25, 0, -0.25}, {0.25, 0.5, 0.25}, black);
  SteppedBake bake(backend(), b, {"lightmap.resolution=64", "lightmap.texels_per_meter=12", "gpu.batch=32", "solver.patch_size=1"});
  const ShotSums sums = per_shot_sums(bake);
  const double exitance = kPi;
  record("highest_sum", sums.highest);
  record("highest_irradiance_over_exitance", sums.highest_irradiance / exitance);
  EXPECT_LE(sums.highest, 1);
  EXPECT_LE(sums.highest_irradiance, 0.5 * exitance);
}

TEST_P(Contact, CoplanarAndInterpenetratingSurfacesStayFinite) {
  // A floor with a second, overlapping quad in its very plane (z-fighting), two quads cutting
  // through each other in an X, and a box sunk half into the floor, lit by an emitter and a
  // point light.
  SceneBuilder b;
  const int white = b.add_material({.name = "white", .base_color = {0.8, 0.8, 0.8}});
  const int red = b.add_material({.name = "red", .base_color = {0.7, 0.1, 0.1}, .double_sided = true});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0.5, 0.5, 0.5}, .emissive = {2, 2, 2}});
  b.add_quad({-1, 0, -1}, {0, 0, 2}, {2, 0, 0}, white);
  b.add_quad({-0.5, 0, -0.5}, {0, 0, 1.2}, {1.3, 0, 0}, red);                              // coplanar, overlapping
  b.add_quad({-0.4, -0.2, 0.3}, {0.8, 0.8, 0}, {0, 0, 0.5}, red);                          // the X: one leaf
  b.add_quad({-0.4, 0.6, 0.3}, {0.8, -0.8, 0}, {0, 0, 0.5}, red);                          // the other leaf
  add_box_exterior(b, {0.3, -0.2, -0.7}, {0.7, 0.2, -0.3}, white);                       // sunk half into the floor
  b.add_quad({-0.2, 1.2, -0.2}, {0.4, 0, 0}, {0, 0, 0.4}, lamp);
  b.add_light({.type = "point", .intensity = 0.5, .position = {0.1, 0.3, 0.1}});
  SteppedBake bake(backend(), b, {"lightmap.resolution=128", "lightmap.texels_per_meter=16", "solver.patch_size=2"});
  ASSERT_TRUE(bake.run(1e-3, 3000));
  const Solution s = bake.state();
  EXPECT_TRUE(solution_finite(s));
  EXPECT_LE(bake.residual(), 1e-3);
  record("worst_imbalance", bake.worst_imbalance());
  record("lowest_escaped", bake.lowest_escaped());
}

TEST_P(Contact, ClosedBoxLetsNoLightOut) {
  // A grey box, closed and facing inward, around a point light and an emitting patch; outside
  // it a floor and a wall. Single-sided walls still occlude from both sides (docs/elements.md),
  // so the outside must stay dark. Measured, as a fraction of the emitted power:
  // - reference: 2.9e-4 leaks, onto isolated floor texels (H up to 0.17 W/m^2) whose shadow rays
  //   pass along the box's quad diagonals (Embree's default, non-watertight intersection); and
  //   the point light's receivers gather 0.44% more than its 4 pi I output (point-sampled
  //   solid angle of the ceiling texels 0.2 m above it), which conservation now scales away.
  // - vulkan: 1.6e-4 leaks (H up to 0.035 W/m^2). It was 5.6%, through the rim of the point
  //   light's maps, where clipped triangles left pixels empty; the edges are now cut by the
  //   angle they subtend and receivers look up from inside the rim (docs/gpu.md).
  SceneBuilder b;
  const int grey = b.add_material({.name = "grey", .base_color = {0.5, 0.5, 0.5}});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {4, 4, 4}, .double_sided = true});
  const int outside = b.add_material({.name = "outside", .base_color = {0, 0, 0}});
  b.add_box_interior({-0.5, 0.1, -0.5}, {0.5, 1.1, 0.5}, grey);
  b.add_quad({-0.1, 0.6, -0.1}, {0.2, 0, 0}, {0, 0, 0.2}, lamp);          // floating, two-sided
  b.add_light({.type = "point", .intensity = 1, .position = {0.2, 0.9, 0.2}});
  b.add_quad({-2, 0, -2}, {0, 0, 4}, {4, 0, 0}, outside);                 // the floor under the box, facing up
  b.add_quad({1, 0, -1}, {0, 0, 2}, {0, 1.5, 0}, outside);                // a wall beside it, facing -x
  SteppedBake bake(backend(), b, {"lightmap.resolution=128", "lightmap.texels_per_meter=10", "solver.patch_size=2"});
  bake.set_allowed_gain(balance_tolerance(backend()));
  ASSERT_TRUE(bake.run(1e-3, 2000));
  record("lowest_escaped", bake.lowest_escaped());
  const Solution s = bake.state();
  ASSERT_TRUE(solution_finite(s));
  double leaked = 0, worst = 0;
  for (std::size_t i = 0; i < bake.elements().size(); ++i) {
    if (bake.elements().reflectance_r[i] > 0 || bake.elements().emission_r[i] > 0) continue;  // the outside receivers
    leaked += s.irradiance[3 * i] * bake.elements().area[i];
    worst = std::max(worst, s.irradiance[3 * i]);
  }
  const double emitted_red = bake.energy().emitted / 3;
  record("leaked_fraction", leaked / emitted_red);
  record("worst_outside_irradiance", worst);
  EXPECT_LE(leaked, 5e-4 * emitted_red);
}

INSTANTIATE_TEST_SUITE_P(Backends, Contact, ::testing::ValuesIn(kBackends), param_name);

}  // namespace
}  // namespace radbake::test
