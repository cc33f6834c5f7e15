// environment=L: a uniform sky all round the scene (docs/units.md "Environment"), against the
// irradiance a uniform sky gives in closed form.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <string>

#include "gpu_support.h"

namespace radbake::test {
namespace {

class Environment : public BackendTest {};

double mean_irradiance(const BakeResult& r, const std::function<bool(std::size_t)>& select) {
  double power = 0, area = 0;
  for (std::size_t i = 0; i < r.elements.size(); ++i)
    if (select(i)) power += r.solution.irradiance[3 * i] * r.elements.area[i], area += r.elements.area[i];
  EXPECT_GT(area, 0);
  return area > 0 ? power / area : 0;
}

TEST_P(Environment, AnOpenFaceGetsPiTimesTheSkysRadianceOnEitherSide) {
  SceneBuilder b;
  const int black = b.add_material({.name = "black", .base_color = {0, 0, 0}});
  b.add_quad({0, 0, 0}, {0, 0, 1}, {1, 0, 0}, black);   // facing up
  b.add_quad({3, -1, 0}, {1, 0, 0}, {0, 0, 1}, black);  // facing down, beside and below it: neither sees the other
  const BakeResult r = bake_scene(b, {"lightmap.resolution=32", "environment=2,1,0.5"});
  const auto up = [&](std::size_t i) { return r.elements.normal_y[i] > 0.5; };
  const auto down = [&](std::size_t i) { return r.elements.normal_y[i] < -0.5; };
  for (const auto& select : {std::function<bool(std::size_t)>(up), std::function<bool(std::size_t)>(down)}) {
    const double h = mean_irradiance(r, select);
    RecordProperty("irradiance_over_pi_l", std::to_string(h / (2 * kPi)));
    EXPECT_NEAR(h, 2 * kPi, 1e-3 * 2 * kPi);
  }
  // Green and blue in proportion.
  double green = 0;
  for (std::size_t i = 0; i < r.elements.size(); ++i) green += r.solution.irradiance[3 * i + 1] / r.solution.irradiance[3 * i];
  EXPECT_NEAR(green / r.elements.size(), 0.5, 1e-6);
  EXPECT_EQ(make_report(r)["lights"], 256);
}

TEST_P(Environment, AWallHidesTheSkyAsTheViewFactorSays) {
  // A black floor beside a black wall 10 m high and 40 m long: a floor point 1 m from the wall's
  // foot sees the sky but for the wall's view factor, (1 - x / sqrt(x^2 + h^2)) / 2 for an
  // infinite wall (here 0.4502; the wall's ends, 20 m off, change it by under 0.1%).
  SceneBuilder b;
  const int black = b.add_material({.name = "black", .base_color = {0, 0, 0}});
  b.add_quad({0, 0, -20}, {0, 0, 40}, {20, 0, 0}, black, 4);   // floor, x in [0, 20], facing up
  b.add_quad({0, 0, -20}, {0, 10, 0}, {0, 0, 40}, black, 4);   // wall at x = 0, facing +x
  const BakeResult r = bake_scene(b, {"lightmap.resolution=128", "lightmap.texels_per_meter=2", "environment=1"});
  const auto near_wall = [&](std::size_t i) {
    const Vec3 p = r.elements.position(i);
    return r.elements.normal_y[i] > 0.5 && p.x > 0.75 && p.x < 1.25 && std::abs(p.z) < 4;
  };
  const double x = 1, h = 10, expected = kPi * (1 - (1 - x / std::sqrt(x * x + h * h)) / 2);
  const double got = mean_irradiance(r, near_wall);
  RecordProperty("near_wall_over_expected", std::to_string(got / expected));
  EXPECT_NEAR(got, expected, 0.03 * expected);
}

TEST_P(Environment, TheInsideOfAClosedBoxStaysDark) {
  SceneBuilder b;
  const int grey = b.add_material({.name = "grey", .base_color = {0.5, 0.5, 0.5}});
  b.add_box_interior({0, 0, 0}, {1, 1, 1}, grey);
  b.add_box({2, 0, 0}, {3, 1, 1}, grey);  // and a solid beside it, lit outside
  const BakeResult r = bake_scene(b, {"lightmap.resolution=64", "environment=1", "environment.directions=64"});
  const double inside = mean_irradiance(r, [&](std::size_t i) { return r.elements.position_x[i] < 1.5; });
  // The reference's rays let nothing in; the vulkan maps let a little light through within a map
  // pixel of the box's edges, where the walls are seen edge-on (measured 0.12% of the outside's).
  if (backend() == "reference") EXPECT_EQ(inside, 0);
  EXPECT_LE(inside, 2e-3 * kPi);
  EXPECT_GT(mean_irradiance(r, [&](std::size_t i) { return r.elements.position_x[i] > 1.5; }), 0.5 * kPi);
}

TEST(EnvironmentSetting, TakesOneRadianceOrThreeAndRefusesTheRest) {
  EXPECT_EQ(parse_settings({"environment=0.5"}).environment.y, 0.5);
  EXPECT_EQ(parse_settings({"environment=1,2,3"}).environment.z, 3);
  for (const char* bad : {"environment=1,2", "environment=-1", "environment=sky", "environment=1,,2", "environment.directions=8"})
    EXPECT_THROW(parse_settings({bad}), SettingsError) << bad;
  // A scene with nothing lit but the sky is not "a scene with no light".
  SceneBuilder b;
  const int grey = b.add_material({.name = "grey"});
  b.add_quad({0, 0, 0}, {0, 0, 1}, {1, 0, 0}, grey);
  const BakeResult r = bake(b.load(), parse_settings({"quality=custom", "solver.backend=reference", "lightmap.resolution=16",
                                                     "environment=1", "environment.directions=16"}));
  EXPECT_TRUE(r.plan.light);
  for (const std::string& w : r.scene.report.warnings) EXPECT_EQ(w.find("no light"), std::string::npos) << w;
}

INSTANTIATE_TEST_SUITE_P(Backends, Environment, ::testing::ValuesIn(kBackends));

}  // namespace
}  // namespace radbake::test
