// Geometry that strains the texel elements and the shooter selection: slivers, triangles
// smaller than a texel, a thousand small emitters and one tiny very bright one.
#include <gtest/gtest.h>

#include <cmath>

#include "stability_support.h"

namespace radbake::test {
namespace {

double scene_area(const Scene& scene) {
  double area = 0;
  for (const Triangle& t : scene.triangles) area += t.area();
  return area;
}

class Geometry : public BackendTest {};

TEST_P(Geometry, SliversAndSubTexelTrianglesKeepTheirArea) {
  SceneBuilder b;
  const int white = b.add_material({.name = "white", .base_color = {0.7, 0.7, 0.7}});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}});
  b.add_quad({-1, 0, -1}, {0, 0, 2}, {2, 0, 0}, white);  // floor
  // Slivers of aspect 1e4: 1 m long, 1e-4 m wide, standing up and lying at angles.
  for (int k = 0; k < 8; ++k) {
    const double x = -0.8 + 0.2 * k;
    b.add_mesh({{x, 0.1, -0.5}, {x, 0.1, 0.5}, {x, 0.1001, 0}}, {0, 1, 2}, white);                // vertical sliver
    b.add_mesh({{x, 0.3, -0.5}, {x + 1e-4, 0.3, -0.5}, {x, 0.3 + 0.1 * k, 0.5}}, {0, 2, 1}, white);  // tilted sliver
  }
  // Triangles a tenth of a texel across (texels are 1/16 m), facing down over the floor.
  for (int k = 0; k < 20; ++k) {
    const double x = -0.9 + 0.09 * k;
    b.add_mesh({{x, 0.5, 0.7}, {x + 0.006, 0.5, 0.7}, {x, 0.5, 0.706}}, {0, 1, 2}, white);
  }
  b.add_quad({-0.2, 1, -0.2}, {0.4, 0, 0}, {0, 0, 0.4}, lamp);
  SteppedBake bake(backend(), b, {"lightmap.resolution=256", "lightmap.texels_per_meter=16", "solver.patch_size=2"});
  const double expected = scene_area(bake.scene()), got = total_element_area(bake.elements());
  record("scene_area", expected);
  record("element_area_relative_error", got / expected - 1);
  record("clipped_triangles", static_cast<double>(bake.elements().clipped_triangles));
  EXPECT_EQ(bake.scene().report.degenerate_triangles, 0u);
  EXPECT_EQ(bake.elements().clipped_triangles, 0u);
  EXPECT_NEAR(got / expected, 1, 1e-6);
  ASSERT_TRUE(bake.run(1e-3, 3000));
  ASSERT_TRUE(solution_finite(bake.state()));
  record("worst_imbalance", bake.worst_imbalance());
}

// Floor irradiance (red) of the two bakes, texel by texel: relative RMS over the floor.
double floor_difference(const SteppedBake& a, const SteppedBake& b) {
  const Solution sa = a.state(), sb = b.state();
  double sum_sq = 0, sum_ref = 0;
  for (std::size_t i = 0; i < a.elements().size(); ++i) {
    if (a.elements().normal_y[i] < 0.99 || a.elements().position_y[i] > 0.01) continue;
    const double d = sb.irradiance[3 * i] - sa.irradiance[3 * i];
    sum_sq += d * d, sum_ref += sa.irradiance[3 * i] * sa.irradiance[3 * i];
  }
  return std::sqrt(sum_sq / sum_ref);
}

SceneBuilder thousand_emitters() {
  // 1024 emitting squares of 2 cm in a 32 x 32 grid, 0.8 m over a grey floor, facing down.
  SceneBuilder b;
  const int grey = b.add_material({.name = "grey", .base_color = {0.5, 0.5, 0.5}});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}, .emissive_strength = 20});
  b.add_quad({-1, 0, -1}, {0, 0, 2}, {2, 0, 0}, grey);
  std::vector<Vec3> positions;
  std::vector<std::uint32_t> indices;
  for (int i = 0; i < 32; ++i)
    for (int j = 0; j < 32; ++j) {
      const Vec3 corner{-0.8 + 0.05 * i, 0.8, -0.8 + 0.05 * j};
      const auto first = static_cast<std::uint32_t>(positions.size());
      positions.insert(positions.end(), {corner, corner + Vec3{0.02, 0, 0}, corner + Vec3{0.02, 0, 0.02}, corner + Vec3{0, 0, 0.02}});
      indices.insert(indices.end(), {first, first + 1, first + 2, first, first + 2, first + 3});
    }
  b.add_mesh(positions, indices, lamp);
  return b;
}

TEST(ManyEmitters, AThousandSmallEmittersAgreeAcrossBackends) {
  // 8 texels/m: each 2 cm emitter is one texel, the floor 16 x 16 texels.
  const std::vector<std::string> settings = {"lightmap.resolution=256", "lightmap.texels_per_meter=8", "solver.stop_residual=1e-3",
                                             "solver.patch_size=1", "gpu.batch=32"};
  SteppedBake reference("reference", thousand_emitters(), settings), vulkan("vulkan", thousand_emitters(), settings);
  ASSERT_TRUE(reference.run(1e-3, 5000));
  ASSERT_TRUE(vulkan.run(1e-3, 5000));
  ASSERT_TRUE(solution_finite(reference.state()));
  ASSERT_TRUE(solution_finite(vulkan.state()));
  const double difference = floor_difference(reference, vulkan);
  record("emitter_elements", static_cast<double>(reference.elements().size()));
  record("floor_relative_rms", difference);
  record("absorbed_ratio", vulkan.energy().absorbed / reference.energy().absorbed);
  // Measured: floor RMS 5.9e-8 (the floor's light is direct, the same kernel in float and in
  // double), absorbed power 1.00005 (the rest of the bake, shot in another order).
  EXPECT_LT(difference, 1e-4);
  EXPECT_NEAR(vulkan.energy().absorbed / reference.energy().absorbed, 1, 1e-3);
}

TEST_P(Geometry, ATinyVeryBrightEmitterActsAsAPointSource) {
  // A 5 mm square (a twelfth of a texel) of radiance 1e5, 0.5 m over a black floor, facing down:
  // from the floor it is a point source of intensity L A, so H = L A cos^2 / r^2 at distance r.
  SceneBuilder b;
  const int black = b.add_material({.name = "black", .base_color = {0, 0, 0}});
  const double radiance = 1e5, side = 0.005;
  const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}, .emissive_strength = radiance});
  b.add_quad({-1, 0, -1}, {0, 0, 2}, {2, 0, 0}, black);
  b.add_quad({-side / 2, 0.5, -side / 2}, {side, 0, 0}, {0, 0, side}, lamp);
  SteppedBake bake(backend(), b, {"lightmap.resolution=128", "lightmap.texels_per_meter=16", "solver.stop_residual=1e-6"});
  ASSERT_TRUE(bake.run(1e-6, 100));
  const Solution s = bake.state();
  ASSERT_TRUE(solution_finite(s));
  double worst = 0;
  int floor_texels = 0;
  for (std::size_t i = 0; i < bake.elements().size(); ++i) {
    if (bake.elements().normal_y[i] < 0.99) continue;
    const Vec3 to_lamp = Vec3{0, 0.5, 0} - bake.elements().position(i);
    const double r2 = dot(to_lamp, to_lamp), cos_angle = to_lamp.y / std::sqrt(r2);
    const double expected = radiance * side * side * cos_angle * cos_angle / r2;
    worst = std::max(worst, std::abs(s.irradiance[3 * i] / expected - 1));
    ++floor_texels;
  }
  record("worst_relative_error", worst);
  EXPECT_GT(floor_texels, 1000);
  EXPECT_LT(worst, 1e-3);
}

INSTANTIATE_TEST_SUITE_P(Backends, Geometry, ::testing::ValuesIn(kBackends), param_name);

}  // namespace
}  // namespace radbake::test
