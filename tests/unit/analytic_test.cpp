// Scenes whose answer is known in closed form, through the real loader and the reference solver.
#include <gtest/gtest.h>

#include <cmath>
#include <map>

#include "gpu_support.h"
#include "reference_solver.h"

namespace radbake::test {
namespace {

TEST(FormFactorKernel, CoaxialParallelDiskIsExact) {
  // A differential area facing a coaxial parallel disk of radius R at height h: R^2 / (R^2 + h^2).
  for (double radius : {0.01, 0.1, 0.5, 1.0, 3.0})
    for (double height : {0.05, 0.5, 1.0, 10.0}) {
      const double expected = radius * radius / (radius * radius + height * height);
      EXPECT_NEAR(point_to_disk(kPi * radius * radius, 1, 1, height * height), expected, 1e-12 * expected)
          << "R=" << radius << " h=" << height;
    }
  EXPECT_EQ(point_to_disk(1, 0, 1, 1), 0);
  EXPECT_EQ(point_to_disk(1, 1, -0.5, 1), 0);
}

// Emitter with exitance pi (radiance 1) and black surfaces: received / emitted power is the form
// factor from the emitter to the receiver.
double plate_form_factor(const std::string& backend, Vec3 emitter_corner, Vec3 eu, Vec3 ev, Vec3 receiver_corner, Vec3 ru, Vec3 rv, Vec3 receiver_normal,
                         const std::vector<std::string>& settings) {
  SceneBuilder b;
  const int emitter = b.add_material({.name = "emitter", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}});
  const int black = b.add_material({.name = "black", .base_color = {0, 0, 0}});
  b.add_quad(emitter_corner, eu, ev, emitter);
  b.add_quad(receiver_corner, ru, rv, black);
  const BakeResult r = bake_on(backend, b, settings);
  EXPECT_EQ(r.solution.stop_reason, StopReason::converged);
  const double received = received_power(r, [&](std::size_t i) { return dot(r.elements.normal(i), receiver_normal) > 0.99; });
  return received / (kPi * length(cross(eu, ev)));
}

class Plates : public BackendTest {};

TEST_P(Plates, ParallelCoaxialUnitSquaresAtDistanceOne) {
  const double f = plate_form_factor(backend(), {0, 1, 0}, {1, 0, 0}, {0, 0, 1}, {0, 0, 0}, {0, 0, 1}, {1, 0, 0}, {0, 1, 0},
                                     {"lightmap.resolution=64", "lightmap.texels_per_meter=24"});
  EXPECT_NEAR(f, 0.199825, 0.01 * 0.199825);  // Howell's catalogue
}

TEST_P(Plates, PerpendicularUnitSquaresSharingAnEdge) {
  // Emitter in the plane x = 0 facing +x; receiver the floor y = 0 facing +y; shared edge along z.
  const double f = plate_form_factor(backend(), {0, 0, 0}, {0, 1, 0}, {0, 0, 1}, {0, 0, 0}, {0, 0, 1}, {1, 0, 0}, {0, 1, 0},
                                     {"lightmap.resolution=128", "lightmap.texels_per_meter=48", "solver.subdisks=3"});
  EXPECT_NEAR(f, 0.200044, 0.02 * 0.200044);
}

TEST_P(Plates, IrradianceUnderTheCentreOfAnEmittingSquare) {
  SceneBuilder b;
  const int emitter = b.add_material({.name = "emitter", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}});
  const int black = b.add_material({.name = "black", .base_color = {0, 0, 0}});
  b.add_quad({-0.5, 1, -0.5}, {1, 0, 0}, {0, 0, 1}, emitter);
  b.add_quad({-0.01, 0, -0.01}, {0, 0, 0.02}, {0.02, 0, 0}, black);  // a small receiver at the centre
  const BakeResult r = bake_scene(b, {"lightmap.resolution=64", "lightmap.texels_per_meter=32"});
  const double exitance = kPi;
  double weighted = 0, area = 0;
  for (std::size_t i = 0; i < r.elements.size(); ++i)
    if (r.elements.normal_y[i] > 0.99) weighted += r.solution.irradiance[3 * i] * r.elements.area[i], area += r.elements.area[i];
  ASSERT_GT(area, 0);
  EXPECT_NEAR(weighted / area / exitance, 0.239456, 0.01 * 0.239456);
}

// The unit-cube furnace at 8 texels per metre: coarse on purpose, so the tests stay fast and
// the edges and corners, where the point-to-disk kernel is least accurate, weigh a lot.
BakeResult furnace(const std::string& backend, double rho) {
  SceneBuilder b;
  const int wall = b.add_material({.name = "furnace", .base_color = {rho, rho, rho}, .emissive = {1, 1, 1}});
  b.add_box_interior({0, 0, 0}, {1, 1, 1}, wall);
  std::vector<std::string> settings = {"lightmap.resolution=64", "lightmap.texels_per_meter=8", "solver.stop_residual=1e-6"};
  // Nothing in a closed box occludes anything, so a coarse, untessellated visibility map loses
  // nothing here, and full batches keep the ~30k shots this residual takes quick.
  if (backend == "vulkan") settings.insert(settings.end(), {"gpu.batch=32", "gpu.visibility_resolution=32", "gpu.max_edge=10"});
  return bake_on(backend, b, settings);
}

// In a closed box every shot's form factors sum to one, so with black walls nothing may escape
// but what the discretisation loses.
double furnace_form_factor_sum(const std::string& backend) {
  static std::map<std::string, double> sums;
  if (!sums.count(backend)) {
    const BakeResult r = furnace(backend, 0);
    sums[backend] = 1 - r.solution.energy.escaped / r.solution.energy.emitted;
  }
  return sums[backend];
}

// The cast pass (visibility_cast.comp.glsl) at the largest maps: lavapipe silently ends all of
// an invocation's loops after 65535 iterations in all, and one workgroup's loops over the boxes
// of pieces filling a 2048^2 map ran past that, so the maps of a closed box came out 40% empty
// and 0.7% of the light escaped in three iterations. A box inside makes the maps needed (an
// empty box needs none: docs/effects.md); nothing may escape.
TEST(CastPass, MapsOfAClosedBoxLoseNothingAt2048) {
  SceneBuilder b;
  const int wall = b.add_material({.name = "black", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}});
  b.add_box_interior({0, 0, 0}, {1, 1, 1}, wall);
  b.add_box({0.4, 0.4, 0.4}, {0.6, 0.6, 0.6}, wall);
  const BakeResult r = bake_on("vulkan", b, {"lightmap.resolution=64", "lightmap.texels_per_meter=8", "solver.max_iterations=3",
                                             "gpu.batch=4", "gpu.visibility_resolution=2048", "gpu.visibility_min_resolution=2048"});
  ASSERT_GT(r.solution.energy.emitted, 0);
  EXPECT_LT(r.solution.energy.escaped / r.solution.energy.emitted, 1e-6);
}

class Furnace : public BackendTest {};

TEST_P(Furnace, FormFactorsOfAClosedBoxSumToOne) { EXPECT_NEAR(furnace_form_factor_sum(backend()), 1, 1e-5); }

class FurnaceReflectance : public ValidatedTest<std::tuple<std::string, double>> {};

TEST_P(FurnaceReflectance, ClosedBoxReachesEOverOneMinusRho) {
  // Every face emits E and reflects rho: B = E / (1 - rho) everywhere. Every shot in the closed
  // box is scaled to deliver exactly its power (solver.normalize_shots), so S = 1 above and the
  // mean reaches E / (1 - rho) to the stop residual. Texel by texel the point-sampled factors are
  // not reciprocal next to the edges, so single texels may sit a little above or below it.
  const auto& [backend, rho] = GetParam();
  const BakeResult r = furnace(backend, rho);
  ASSERT_EQ(r.solution.stop_reason, StopReason::converged);
  const double exact = kPi / (1 - rho), discrete = kPi / (1 - rho * furnace_form_factor_sum(backend));
  double worst = 0, mean = 0, area = 0;
  for (std::size_t i = 0; i < r.elements.size(); ++i) {
    const double b_i = r.solution.radiosity[3 * i];
    worst = std::max(worst, std::abs(b_i - exact) / exact);
    mean += b_i * r.elements.area[i];
    area += r.elements.area[i];
  }
  mean /= area;
  RecordProperty("worst_relative_error", std::to_string(worst));
  RecordProperty("mean_over_exact", std::to_string(mean / exact));
  // Measured, identical on both backends: mean / exact 1.000000 at rho 0.5 and 0.999999 at 0.9;
  // worst texel 0.75% and 1.7% off (it was 5% and 15% before shots were normalised).
  EXPECT_NEAR(mean / discrete, 1, 1e-4);
  EXPECT_NEAR(mean / exact, 1, 1e-4);
  EXPECT_LT(worst, rho < 0.7 ? 0.01 : 0.025);
}

INSTANTIATE_TEST_SUITE_P(Backends, FurnaceReflectance, ::testing::Combine(::testing::ValuesIn(kBackends), ::testing::Values(0.5, 0.9)),
                         [](const auto& param_info) {
                           return std::get<0>(param_info.param) + "_rho" + std::to_string(int(std::get<1>(param_info.param) * 10));
                         });

class Lights : public BackendTest {};

TEST_P(Lights, PointLightOnAFloorDeliversIntensityTimesSolidAngle) {
  SceneBuilder b;
  const int black = b.add_material({.name = "black", .base_color = {0, 0, 0}});
  b.add_quad({-1, 0, -1}, {0, 0, 2}, {2, 0, 0}, black);
  b.add_light({.type = "point", .color = {1, 0.5, 0.25}, .intensity = 8, .position = {0, 0.5, 0}});
  const BakeResult r = bake_scene(b, {"lightmap.resolution=128", "lightmap.texels_per_meter=48"});
  // Solid angle of a 2a x 2b rectangle seen from height c over its centre.
  const double a = 1, c = 0.5;
  const double omega = 4 * std::asin(a * a / ((a * a + c * c)));
  for (int ch = 0; ch < 3; ++ch) {
    const double intensity = 8 * std::array{1.0, 0.5, 0.25}[ch];
    EXPECT_NEAR(received_power(r, [](std::size_t) { return true; }, ch), intensity * omega, 0.005 * intensity * omega);
  }
}

TEST_P(Lights, HardSpotConeDeliversIntensityTimesConeSolidAngle) {
  SceneBuilder b;
  const int black = b.add_material({.name = "black", .base_color = {0, 0, 0}});
  b.add_quad({-2, 0, -2}, {0, 0, 4}, {4, 0, 0}, black);
  const double outer = 0.5;
  b.add_light({.type = "spot", .intensity = 5, .position = {0, 1, 0}, .direction = {0, -1, 0}, .inner_cone = outer - 1e-6,
               .outer_cone = outer});
  const BakeResult r = bake_scene(b, {"lightmap.resolution=256", "lightmap.texels_per_meter=60"});
  const double expected = 5 * 2 * kPi * (1 - std::cos(outer));
  EXPECT_NEAR(received_power(r, [](std::size_t) { return true; }), expected, 0.01 * expected);
}

TEST_P(Lights, DirectionalLightFollowsLambertsCosine) {
  SceneBuilder b;
  const int black = b.add_material({.name = "black", .base_color = {0, 0, 0}});
  b.add_quad({0, 0, 0}, {0, 0, 1}, {1, 0, 0}, black);
  const double angle = 0.6;
  b.add_light({.type = "directional", .intensity = 3, .direction = {std::sin(angle), -std::cos(angle), 0}});
  const BakeResult r = bake_scene(b, {"lightmap.resolution=32", "lightmap.texels_per_meter=16"});
  for (std::size_t i = 0; i < r.elements.size(); ++i) EXPECT_NEAR(r.solution.irradiance[3 * i], 3 * std::cos(angle), 1e-6);
}

TEST_P(Lights, OccluderCastsAShadowAndLitTexelsGetLambert) {
  SceneBuilder b;
  const int black = b.add_material({.name = "black", .base_color = {0, 0, 0}});
  b.add_quad({-1, 0, -1}, {0, 0, 2}, {2, 0, 0}, black);              // floor
  b.add_quad({-0.1, 0.5, -0.1}, {0.2, 0, 0}, {0, 0, 0.2}, black);    // occluder facing down, at half height
  b.add_light({.type = "point", .intensity = 1, .position = {0, 1, 0}});
  const BakeResult r = bake_scene(b, {"lightmap.resolution=128", "lightmap.texels_per_meter=48"});
  int shadowed = 0, lit = 0;
  for (std::size_t i = 0; i < r.elements.size(); ++i) {
    if (r.elements.normal_y[i] < 0.99) continue;  // floor only
    const Vec3 p = r.elements.position(i);
    // The umbra is the occluder's shadow, 0.2 x 0.2 at half height -> 0.4 x 0.4 on the floor.
    if (std::abs(p.x) < 0.18 && std::abs(p.z) < 0.18) {
      EXPECT_EQ(r.solution.irradiance[3 * i], 0) << "shadowed texel at " << p.x << "," << p.z;
      ++shadowed;
    } else if (std::abs(p.x) > 0.22 || std::abs(p.z) > 0.22) {
      const Vec3 d = Vec3{0, 1, 0} - p;
      const double expected = d.y / std::pow(length(d), 3);
      EXPECT_NEAR(r.solution.irradiance[3 * i], expected, 1e-5 * expected);
      ++lit;
    }
  }
  EXPECT_GT(shadowed, 100);
  EXPECT_GT(lit, 1000);
}

INSTANTIATE_TEST_SUITE_P(Backends, Plates, ::testing::ValuesIn(kBackends), [](const auto& param_info) { return param_info.param; });
INSTANTIATE_TEST_SUITE_P(Backends, Furnace, ::testing::ValuesIn(kBackends), [](const auto& param_info) { return param_info.param; });
INSTANTIATE_TEST_SUITE_P(Backends, Lights, ::testing::ValuesIn(kBackends), [](const auto& param_info) { return param_info.param; });

TEST(Energy, BalancesAtEveryIterationToOnePartInABillion) {
  // An open scene with an emitter, coloured walls and a point light: every shot's power is
  // accounted for as absorbed, still unshot, or escaped.
  SceneBuilder b;
  const int red = b.add_material({.name = "red", .base_color = {0.63, 0.065, 0.05}});
  const int white = b.add_material({.name = "white", .base_color = {0.725, 0.71, 0.68}});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0.78, 0.78, 0.78}, .emissive = {1, 12.0 / 17, 4.0 / 17},
                                   .emissive_strength = 17});
  b.add_quad({0, 0, 0}, {0, 0, 1}, {1, 0, 0}, white);          // floor
  b.add_quad({1, 0, 0}, {0, 0, 1}, {0, 1, 0}, red);            // wall x = 1, facing -x
  b.add_quad({0.4, 0.99, 0.4}, {0.2, 0, 0}, {0, 0, 0.2}, lamp);  // emitter facing down
  b.add_light({.type = "point", .intensity = 0.5, .position = {0.3, 0.5, 0.5}});
  const Scene scene = b.load();
  Settings settings = parse_settings({"lightmap.resolution=64", "lightmap.texels_per_meter=20", "solver.patch_size=2"});
  const Atlas atlas = build_atlas(scene, settings);
  const Elements elements = build_elements(scene, atlas);
  ReferenceSolver solver(scene, elements, settings);
  solver.shoot_lights();
  for (int iteration = 0; iteration < 300 && solver.shoot_next_block(); ++iteration) {
    const EnergyBalance e = solver.energy();
    ASSERT_GT(e.emitted, 0);
    const double imbalance = e.emitted - (e.absorbed + e.unshot + e.escaped);
    ASSERT_LT(std::abs(imbalance), 1e-9 * e.emitted) << "iteration " << iteration;
    ASSERT_GE(e.escaped, 0) << "energy created at iteration " << iteration;
  }
}

}  // namespace
}  // namespace radbake::test
