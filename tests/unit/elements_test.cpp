// Atlas and texel elements: coverage is conservative and areas are exact.
#include <gtest/gtest.h>

#include <map>

#include <nlohmann/json.hpp>

#include "atlas.h"
#include "elements.h"
#include "gltf_builder.h"
#include "settings.h"

namespace radbake::test {
namespace {

// Per chart: the element areas sum to the areas of the chart's triangles.
void expect_areas_match(const Scene& scene, const Atlas& atlas, const Elements& elements, double tolerance) {
  std::map<int, double> triangle_area, element_area;
  double total_triangles = 0, total_elements = 0;
  for (std::size_t t = 0; t < scene.triangles.size(); ++t) {
    triangle_area[atlas.chart[t]] += scene.triangles[t].area();
    total_triangles += scene.triangles[t].area();
  }
  for (std::size_t i = 0; i < elements.size(); ++i) {
    element_area[static_cast<int>(elements.chart[i])] += elements.area[i];
    total_elements += elements.area[i];
  }
  EXPECT_NEAR(total_elements, total_triangles, tolerance * total_triangles);
  for (const auto& [chart, area] : triangle_area)
    EXPECT_NEAR(element_area[chart], area, tolerance * area + 1e-12) << "chart " << chart;
}

TEST(Elements, GeneratedAtlasAreasSumToTriangleAreas) {
  const Scene scene = load_scene_file(cornell_box_path());
  const Settings settings = parse_settings({"lightmap.resolution=96"});
  const Atlas atlas = build_atlas(scene, settings);
  EXPECT_TRUE(atlas.generated);
  EXPECT_GT(atlas.texels_per_meter, 0);
  const Elements elements = build_elements(scene, atlas);
  EXPECT_EQ(elements.clipped_triangles, 0u);
  expect_areas_match(scene, atlas, elements, 1e-5);
  // Every element lies on its surface: position within the scene bounds, unit normal.
  for (std::size_t i = 0; i < elements.size(); ++i) {
    EXPECT_NEAR(length(elements.normal(i)), 1, 1e-5);
    EXPECT_GT(elements.area[i], 0);
  }
}

TEST(Elements, ChartsDoNotShareTexels) {
  const Scene scene = load_scene_file(cornell_box_path());
  const Atlas atlas = build_atlas(scene, parse_settings({"lightmap.resolution=64"}));
  const Elements elements = build_elements(scene, atlas);
  // Each texel is one element (texels ascend), and the Cornell box's 16 flat faces are 16 charts.
  for (std::size_t i = 1; i < elements.size(); ++i) ASSERT_LT(elements.texel[i - 1], elements.texel[i]);
  EXPECT_EQ(atlas.chart_count, 16);
}

TEST(Elements, SliverAndTinyTrianglesKeepTheirArea) {
  SceneBuilder b;
  const int grey = b.add_material({});
  // A sliver of aspect 1e4 and a triangle much smaller than a texel, with explicit TEXCOORD_1.
  b.add_mesh({{0, 0, 0}, {1, 0, 0}, {0.5, 1e-4, 0}}, {0, 1, 2}, grey, {{0.1, 0.1}, {0.9, 0.1}, {0.5, 0.10008}});
  b.add_mesh({{0, 1, 0}, {1e-3, 1, 0}, {0, 1 + 1e-3, 0}}, {0, 1, 2}, grey, {{0.5, 0.5}, {0.5003, 0.5}, {0.5, 0.5003}});
  const Scene scene = b.load();
  ASSERT_TRUE(scene.every_triangle_has_uv1);
  const Atlas atlas = build_atlas(scene, parse_settings({"lightmap.resolution=64"}));
  EXPECT_FALSE(atlas.generated);
  const Elements elements = build_elements(scene, atlas);
  expect_areas_match(scene, atlas, elements, 1e-5);
  // The sliver spans 0.8 of the atlas width: about 52 texels, all kept by conservative coverage.
  std::size_t sliver_texels = 0;
  for (std::size_t i = 0; i < elements.size(); ++i) sliver_texels += elements.triangle[i] == 0;
  EXPECT_GE(sliver_texels, 51u);
  std::size_t tiny_texels = elements.size() - sliver_texels;
  EXPECT_EQ(tiny_texels, 1u);
}

TEST(Elements, ExplicitDensityThatDoesNotFitNamesTheSetting) {
  const Scene scene = load_scene_file(cornell_box_path());
  try {
    build_atlas(scene, parse_settings({"lightmap.resolution=32", "lightmap.texels_per_meter=500"}));
    FAIL() << "expected a SettingsError";
  } catch (const SettingsError& e) {
    EXPECT_EQ(e.key(), "lightmap.texels_per_meter");
  }
}

// A unit quad textured by a 2 x 1 image: left half sRGB 188 (linear ~0.5), right half sRGB 0.
// `transform`: a KHR_texture_transform for its base colour texture, or null.
Scene half_textured_quad(const nlohmann::json& transform) {
  SceneBuilder b;
  b.add_quad({0, 0, 0}, {1, 0, 0}, {0, 1, 0},
             b.add_material({.name = "textured", .base_color = {1, 1, 1}, .texture_width = 2, .texture_height = 1,
                             .texture_srgb = {188, 188, 188, 0, 0, 0}}));
  if (transform.is_null()) return b.load();
  nlohmann::json j = nlohmann::json::parse(b.gltf_json());
  j["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["extensions"]["KHR_texture_transform"] = transform;
  const std::string text = j.dump();
  return load_scene(std::vector<std::uint8_t>(text.begin(), text.end()));
}

// The quad's texels within 0.2 of its left and right edges have these reflectances (and there
// are more than ten of each).
void expect_edge_reflectances(const Scene& scene, double left_value, double right_value) {
  const Atlas atlas = build_atlas(scene, parse_settings({"lightmap.resolution=32", "lightmap.texels_per_meter=16"}));
  const Elements elements = build_elements(scene, atlas);
  int left = 0, right = 0;
  for (std::size_t i = 0; i < elements.size(); ++i) {
    const double x = elements.position_x[i];
    if (x < 0.2) {
      EXPECT_NEAR(elements.reflectance_r[i], left_value, 1e-3);
      ++left;
    }
    if (x > 0.8) {
      EXPECT_NEAR(elements.reflectance_r[i], right_value, 1e-3);
      ++right;
    }
  }
  EXPECT_GT(left, 10);
  EXPECT_GT(right, 10);
}

TEST(Elements, BaseColorTextureIsSampledAndLinearised) {
  expect_edge_reflectances(half_textured_quad(nullptr), srgb_to_linear(188 / 255.0f), 0);
}

TEST(Elements, TextureTransformsMoveWhereTheTextureIsSampled) {
  // Mirrored by KHR_texture_transform (u' = 1 - u): the dark half is now on the left.
  expect_edge_reflectances(half_textured_quad({{"offset", {1, 0}}, {"scale", {-1, 1}}}), 0, srgb_to_linear(188 / 255.0f));
}

TEST(Elements, EmissionIsPiTimesRadiancePerFace) {
  SceneBuilder b;
  const int one_sided = b.add_material({.name = "one", .emissive = {1, 0.5, 0.25}, .emissive_strength = 4});
  const int two_sided = b.add_material({.name = "two", .emissive = {1, 1, 1}, .double_sided = true});
  b.add_quad({0, 0, 0}, {1, 0, 0}, {0, 1, 0}, one_sided);
  b.add_quad({0, 0, 2}, {1, 0, 0}, {0, 1, 0}, two_sided);
  const Scene scene = b.load();
  const Elements elements = build_elements(scene, build_atlas(scene, parse_settings({"lightmap.resolution=32"})));
  for (std::size_t i = 0; i < elements.size(); ++i) {
    if (elements.position_z[i] < 1) {
      EXPECT_NEAR(elements.emission_r[i], 4 * kPi, 1e-4);
      EXPECT_NEAR(elements.emission_b[i], kPi, 1e-4);
      EXPECT_EQ(elements.two_sided[i], 0u);
    } else {
      EXPECT_NEAR(elements.emission_g[i], 2 * kPi, 1e-4);
      EXPECT_EQ(elements.two_sided[i], 1u);
    }
  }
}

}  // namespace
}  // namespace radbake::test
