// Degenerate and ambiguous input, and what radbake does with it (tests/stability/README.md).
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "stability_support.h"

namespace radbake::test {
namespace {

const std::vector<std::string> kSettings = {"lightmap.resolution=64", "lightmap.texels_per_meter=16", "solver.stop_residual=1e-4"};

// Power arriving at the elements facing `normal_y` (+1 up, -1 down) of the floor y = 0.
double floor_power(const SteppedBake& bake, double normal_y) {
  const Solution s = bake.state();
  double power = 0;
  for (std::size_t i = 0; i < bake.elements().size(); ++i)
    if (bake.elements().normal_y[i] * normal_y > 0.99 && std::abs(bake.elements().position_y[i]) < 1e-6)
      power += s.irradiance[3 * i] * bake.elements().area[i];
  return power;
}

class Degenerate : public BackendTest {};

TEST_P(Degenerate, ZeroAreaTrianglesAreDroppedAndCounted) {
  SceneBuilder b;
  const int white = b.add_material({.name = "white", .base_color = {0.5, 0.5, 0.5}});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}});
  // A floor quad, then three triangles without area: a repeated index, three collinear points,
  // three identical points.
  b.add_mesh({{0, 0, 0}, {0, 0, 1}, {1, 0, 1}, {1, 0, 0}, {0.2, 0, 0.2}, {0.4, 0, 0.4}, {0.6, 0, 0.6}},
             {0, 1, 2, 0, 2, 3, 0, 0, 1, 4, 5, 6, 4, 4, 4}, white);
  b.add_quad({0.4, 0.8, 0.4}, {0.2, 0, 0}, {0, 0, 0.2}, lamp);
  SteppedBake bake(backend(), b, kSettings);
  EXPECT_EQ(bake.scene().report.degenerate_triangles, 3u);
  EXPECT_EQ(bake.scene().triangles.size(), 4u);
  EXPECT_NEAR(total_element_area(bake.elements()), 1 + 0.04, 1e-6);
  ASSERT_TRUE(bake.run(1e-4, 1000));
  EXPECT_TRUE(solution_finite(bake.state()));
}

TEST_P(Degenerate, DuplicateVerticesGiveTheSameAnswerAsSharedOnes) {
  // The floor as two triangles over 4 shared vertices, and as two triangles with their own 6
  // vertices: the atlas welds positions, so the charts and the answer are the same.
  const auto scene_with = [](bool duplicated) {
    SceneBuilder b;
    const int white = b.add_material({.name = "white", .base_color = {0.5, 0.5, 0.5}});
    const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}});
    if (duplicated)
      b.add_mesh({{0, 0, 0}, {0, 0, 1}, {1, 0, 1}, {0, 0, 0}, {1, 0, 1}, {1, 0, 0}}, {0, 1, 2, 3, 4, 5}, white);
    else
      b.add_mesh({{0, 0, 0}, {0, 0, 1}, {1, 0, 1}, {1, 0, 0}}, {0, 1, 2, 0, 2, 3}, white);
    b.add_quad({0.4, 0.8, 0.4}, {0.2, 0, 0}, {0, 0, 0.2}, lamp);
    return b;
  };
  SteppedBake shared(backend(), scene_with(false), kSettings), duplicated(backend(), scene_with(true), kSettings);
  ASSERT_TRUE(shared.run(1e-4, 1000));
  ASSERT_TRUE(duplicated.run(1e-4, 1000));
  ASSERT_EQ(shared.elements().size(), duplicated.elements().size());
  const Solution a = shared.state(), c = duplicated.state();
  ASSERT_TRUE(solution_finite(c));
  double worst = 0;
  for (std::size_t i = 0; i < a.irradiance.size(); ++i)
    worst = std::max(worst, std::abs(c.irradiance[i] - a.irradiance[i]) / std::max(a.irradiance[i], 1e-12));
  record("worst_relative_difference", worst);
  EXPECT_LT(worst, 1e-6);
}

TEST_P(Degenerate, ClockwiseWindingFacesAwayUnlessDoubleSided) {
  // A floor wound clockwise seen from above faces down: single-sided, it receives nothing from
  // a lamp above it; doubleSided, it receives on its back face (an element of its own, facing up)
  // what the upward floor receives.
  const auto scene_with = [](bool clockwise, bool double_sided) {
    SceneBuilder b;
    const int floor = b.add_material({.name = "floor", .base_color = {0, 0, 0}, .double_sided = double_sided});
    const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}});
    if (clockwise) b.add_quad({0, 0, 0}, {1, 0, 0}, {0, 0, 1}, floor);  // normal -y
    else b.add_quad({0, 0, 0}, {0, 0, 1}, {1, 0, 0}, floor);            // normal +y
    b.add_quad({0.4, 0.8, 0.4}, {0.2, 0, 0}, {0, 0, 0.2}, lamp);
    return b;
  };
  SteppedBake up(backend(), scene_with(false, false), kSettings), down(backend(), scene_with(true, false), kSettings),
      down_two_sided(backend(), scene_with(true, true), kSettings);
  for (SteppedBake* bake : {&up, &down, &down_two_sided}) ASSERT_TRUE(bake->run(1e-4, 1000));
  const double received_up = floor_power(up, 1);
  ASSERT_GT(received_up, 0);
  EXPECT_EQ(floor_power(down, -1), 0);
  EXPECT_EQ(floor_power(down_two_sided, -1), 0) << "the front faces down, away from the lamp";
  const double ratio = floor_power(down_two_sided, 1) / received_up;
  record("two_sided_over_single_sided", ratio);
  EXPECT_NEAR(ratio, 1, 1e-4);
}

TEST_P(Degenerate, DoubleSidedEmitterLightsBothSidesWithTheSameTotalRadiance) {
  // Radiance 1 from each face of a doubleSided lamp between a floor and a ceiling: each gets
  // what a single-sided lamp facing it gives (exitance pi per face, 2 pi in all).
  const auto scene_with = [](bool double_sided) {
    SceneBuilder b;
    const int black = b.add_material({.name = "black", .base_color = {0, 0, 0}});
    const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}, .double_sided = double_sided});
    b.add_quad({0, 0, 0}, {0, 0, 1}, {1, 0, 0}, black);           // floor, facing up
    b.add_quad({0, 1, 0}, {1, 0, 0}, {0, 0, 1}, black);           // ceiling, facing down
    b.add_quad({0.3, 0.5, 0.3}, {0.4, 0, 0}, {0, 0, 0.4}, lamp);  // facing down
    return b;
  };
  SteppedBake one(backend(), scene_with(false), kSettings), two(backend(), scene_with(true), kSettings);
  ASSERT_TRUE(one.run(1e-4, 1000));
  ASSERT_TRUE(two.run(1e-4, 1000));
  const auto ceiling_power = [](const SteppedBake& bake) {
    const Solution s = bake.state();
    double power = 0;
    for (std::size_t i = 0; i < bake.elements().size(); ++i)
      if (bake.elements().position_y[i] > 0.99) power += s.irradiance[3 * i] * bake.elements().area[i];
    return power;
  };
  const double floor_one = floor_power(one, 1);
  record("two_sided_floor_over_single", floor_power(two, 1) / floor_one);
  record("two_sided_ceiling_over_floor", ceiling_power(two) / floor_power(two, 1));
  EXPECT_EQ(ceiling_power(one), 0);
  EXPECT_NEAR(floor_power(two, 1) / floor_one, 1, 1e-4);
  EXPECT_NEAR(ceiling_power(two) / floor_power(two, 1), 1, 0.01);
}

INSTANTIATE_TEST_SUITE_P(Backends, Degenerate, ::testing::ValuesIn(kBackends), param_name);

TEST(DegenerateInput, NonFiniteVertexIsRefusedNamingIt) {
  SceneBuilder b;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  b.add_mesh({{0, 0, 0}, {0, 0, 1}, {nan, 0, 1}}, {0, 1, 2}, b.add_material({.name = "white"}));
  try {
    b.load();
    FAIL() << "expected a SceneError";
  } catch (const SceneError& e) {
    EXPECT_NE(std::string(e.what()).find("vertex 2"), std::string::npos) << e.what();
  }
}

TEST(DegenerateInput, ASceneOfOnlyZeroAreaTrianglesIsRefused) {
  SceneBuilder b;
  b.add_mesh({{0, 0, 0}, {1, 0, 0}, {2, 0, 0}}, {0, 1, 2}, b.add_material({.name = "white"}));
  EXPECT_THROW(b.load(), SceneError);
}

}  // namespace
}  // namespace radbake::test
