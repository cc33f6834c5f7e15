// environment=L: a uniform sky all round the scene (docs/units.md "Environment"), against the
// irradiance a uniform sky gives in closed form.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <string>
#include <unistd.h>

#include "atomic_file.h"
#include "gpu_support.h"
#include "image_io.h"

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

// An equirectangular EXR of `width` x `height` whose pixel (x, y) has radiance `radiance(u, v)`
// (u, v at the pixel's centre), in the test's temporary folder.
std::string write_sky(const std::string& name, int width, int height, const std::function<Vec3(double, double)>& radiance) {
  std::vector<float> pixels(static_cast<std::size_t>(width) * height * 4, 1.0f);
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      const Vec3 l = radiance((x + 0.5) / width, (y + 0.5) / height);
      float* p = &pixels[(static_cast<std::size_t>(y) * width + x) * 4];
      p[0] = static_cast<float>(l.x), p[1] = static_cast<float>(l.y), p[2] = static_cast<float>(l.z);
    }
  const std::filesystem::path path = std::filesystem::temp_directory_path() / ("radbake-sky-" + name + "-" + std::to_string(::getpid()) + ".exr");
  write_file_atomically(path, image::encode_exr(width, height, pixels.data()));
  return path.string();
}

// environment.map: a map of one radiance is the uniform sky (pi L on an open face either way up,
// to the precision of the directions' cells), and a map lit above the horizon only lights what
// faces up.
TEST_P(Environment, AMapOfOneRadianceIsTheUniformSkyAndItsHorizonIsWhereTheMapSaysSo) {
  SceneBuilder b;
  const int black = b.add_material({.name = "black", .base_color = {0, 0, 0}});
  b.add_quad({0, 0, 0}, {0, 0, 1}, {1, 0, 0}, black);   // facing up
  b.add_quad({3, -1, 0}, {1, 0, 0}, {0, 0, 1}, black);  // facing down
  const auto up = [](const BakeResult& r) { return [&r](std::size_t i) { return r.elements.normal_y[i] > 0.5; }; };
  const auto down = [](const BakeResult& r) { return [&r](std::size_t i) { return r.elements.normal_y[i] < -0.5; }; };
  const std::string uniform = write_sky("uniform", 128, 64, [](double, double) { return Vec3{2, 1, 0.5}; });
  const BakeResult r = bake_scene(b, {"lightmap.resolution=32", "environment.map=" + uniform});
  std::printf("uniform map: up %.5f, down %.5f of pi L\n", mean_irradiance(r, up(r)) / (2 * kPi), mean_irradiance(r, down(r)) / (2 * kPi));
  EXPECT_NEAR(mean_irradiance(r, up(r)), 2 * kPi, 5e-3 * 2 * kPi);
  EXPECT_NEAR(mean_irradiance(r, down(r)), 2 * kPi, 5e-3 * 2 * kPi);
  const std::string upper = write_sky("upper", 128, 64, [](double, double v) { return v < 0.5 ? Vec3{1, 1, 1} : Vec3{0, 0, 0}; });
  const BakeResult h = bake_scene(b, {"lightmap.resolution=32", "environment.map=" + upper});
  std::printf("upper-half map: up %.5f, down %.5f of pi L\n", mean_irradiance(h, up(h)) / kPi, mean_irradiance(h, down(h)) / kPi);
  EXPECT_NEAR(mean_irradiance(h, up(h)), kPi, 5e-3 * kPi);
  EXPECT_LT(mean_irradiance(h, down(h)), 5e-3 * kPi);
  std::filesystem::remove(uniform);
  std::filesystem::remove(upper);
}

// The map's axes (bake.h equirect_direction): a bright patch at u = 3/4 on the horizon lies
// along +x, so of four walls round the origin, each facing outwards, only the one facing +x is
// lit, by the patch's L x solid angle.
TEST_P(Environment, AMapsCentreLooksDownMinusZAndThreeQuartersAcrossAlongPlusX) {
  SceneBuilder b;
  const int black = b.add_material({.name = "black", .base_color = {0, 0, 0}});
  b.add_quad({2, 0, -0.5}, {0, 1, 0}, {0, 0, 1}, black);    // at x = 2, facing +x
  b.add_quad({-2, 0, -0.5}, {0, 0, 1}, {0, 1, 0}, black);   // at x = -2, facing -x
  b.add_quad({-0.5, 0, -2}, {0, 1, 0}, {1, 0, 0}, black);   // at z = -2, facing -z
  b.add_quad({-0.5, 0, 2}, {1, 0, 0}, {0, 1, 0}, black);    // at z = 2, facing +z
  // A patch 0.05 wide in u and 0.1 in v about (3/4, 1/2): about 0.0987 sr straight along +x.
  const auto patch = [](double u, double v) { return std::abs(u - 0.75) < 0.025 && std::abs(v - 0.5) < 0.05 ? Vec3{10, 10, 10} : Vec3{0, 0, 0}; };
  const std::string sky = write_sky("patch", 400, 200, patch);
  const BakeResult r = bake_scene(b, {"lightmap.resolution=32", "environment.map=" + sky});
  std::filesystem::remove(sky);
  const double solid_angle = (2 * kPi * 0.05) * (std::cos(kPi * 0.45) - std::cos(kPi * 0.55));
  const auto facing = [&](Vec3 n) {
    return mean_irradiance(r, [&, n](std::size_t i) { return dot(r.elements.normal(i), n) > 0.9; });
  };
  std::printf("patch along +x: +x %.4f, -x %.4f, -z %.4f, +z %.4f of L x solid angle\n", facing({1, 0, 0}) / (10 * solid_angle),
              facing({-1, 0, 0}) / (10 * solid_angle), facing({0, 0, -1}) / (10 * solid_angle), facing({0, 0, 1}) / (10 * solid_angle));
  // The patch's pixels land on the one or two directions nearest +x, within a few degrees of it.
  EXPECT_NEAR(facing({1, 0, 0}), 10 * solid_angle, 0.02 * 10 * solid_angle);
  EXPECT_EQ(facing({-1, 0, 0}), 0);
  EXPECT_LT(facing({0, 0, -1}), 0.1 * 10 * solid_angle);
  EXPECT_LT(facing({0, 0, 1}), 0.1 * 10 * solid_angle);
}

TEST(EnvironmentSetting, AMapIsAnExrGivenAloneAndItsFaultsAreNamed) {
  EXPECT_EQ(parse_settings({"environment.map=/tmp/sky.exr"}).environment_map, "/tmp/sky.exr");
  const auto message = [](const std::vector<std::string>& kv) {
    try {
      parse_settings(kv);
    } catch (const SettingsError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(message({"environment.map=/tmp/sky.hdr"}).find("oiiotool"), std::string::npos);
  EXPECT_NE(message({"environment.map=/tmp/sky.exr", "environment=1"}).find("not both"), std::string::npos);
  SceneBuilder b;
  b.add_quad({0, 0, 0}, {0, 0, 1}, {1, 0, 0}, b.add_material({}));
  const auto bake_error = [&](const std::string& map) {
    try {
      bake(b.load(), parse_settings({"quality=custom", "solver.backend=reference", "lightmap.resolution=16", "environment.map=" + map}));
    } catch (const SettingsError& e) {
      EXPECT_EQ(e.key(), "environment.map");
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(bake_error("/no/such/sky.exr").find("/no/such/sky.exr"), std::string::npos);
  const std::string negative = write_sky("negative", 8, 4, [](double u, double) { return u > 0.5 ? Vec3{-1, 0, 0} : Vec3{1, 1, 1}; });
  EXPECT_NE(bake_error(negative).find("pixel (4, 0)"), std::string::npos) << bake_error(negative);
  std::filesystem::remove(negative);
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
