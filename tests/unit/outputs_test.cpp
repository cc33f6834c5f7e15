// What an engine samples from the lightmaps (server/engine/outputs.cpp): a bilinear lookup on a
// chart's edge reads texels whose centres lie outside the chart. irradiance.exr is dilated
// (dilate_charts), so such a lookup returns the edge texel's value (issue 15 item 5: a median of
// at least 0.97 of it, p10 0.9), while alpha still marks exactly the covered texels and those
// keep the solver's values.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <string>
#include <tuple>
#include <unistd.h>
#include <vector>

#include <nlohmann/json.hpp>

#include "bake_helpers.h"
#include "image_io.h"
#include "outputs.h"

namespace radbake::test {
namespace {

namespace fs = std::filesystem;

double luminance(const std::vector<float>& image, int res, int x, int y) {
  x = std::clamp(x, 0, res - 1), y = std::clamp(y, 0, res - 1);
  const float* p = &image[(static_cast<std::size_t>(y) * res + x) * 4];
  return 0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2];
}

// GL's bilinear filter with clamped edges: texel centres at (i + 0.5) / res.
double bilinear(const std::vector<float>& image, int res, Vec2 uv) {
  const double fx = uv.x * res - 0.5, fy = uv.y * res - 0.5;
  const int x = static_cast<int>(std::floor(fx)), y = static_cast<int>(std::floor(fy));
  const double ax = fx - x, ay = fy - y;
  return (1 - ay) * ((1 - ax) * luminance(image, res, x, y) + ax * luminance(image, res, x + 1, y)) +
         ay * ((1 - ax) * luminance(image, res, x, y + 1) + ax * luminance(image, res, x + 1, y + 1));
}

double quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1))];
}

// Writes the bake's outputs, checks that irradiance.exr's covered texels are the solver's, and
// returns bilinear lookup / edge texel at 15 points along every chart boundary edge, for the
// written file (first) and for the undilated atlas image (second).
std::pair<std::vector<double>, std::vector<double>> chart_edge_ratios(const BakeResult& r, const std::string& name) {
  const fs::path out = fs::temp_directory_path() / ("radbake-dilation-" + name + "-" + std::to_string(::getpid()));
  write_outputs(r, out);
  const image::RgbaImage exr = image::read_exr(out / "irradiance.exr");
  fs::remove_all(out);
  const int res = r.elements.atlas_resolution;
  EXPECT_EQ(exr.width, res);
  const std::vector<float> solved = atlas_image(r.elements, r.solution.irradiance);
  int covered = 0, filled = 0;
  for (std::size_t p = 0; p < solved.size() / 4; ++p) {
    EXPECT_EQ(exr.pixels[p * 4 + 3], solved[p * 4 + 3]);
    if (solved[p * 4 + 3] > 0) {
      ++covered;
      for (int c = 0; c < 3; ++c) EXPECT_EQ(exr.pixels[p * 4 + c], solved[p * 4 + c]);
    } else if (exr.pixels[p * 4] > 0) {
      ++filled;
    }
  }
  EXPECT_EQ(covered, static_cast<int>(r.elements.size()));
  EXPECT_GT(filled, 0);

  // The charts' boundary edges: UV edges that no other triangle of the same chart shares.
  std::map<std::tuple<int, double, double, double, double>, int> edge_uses;
  for (std::size_t t = 0; t < r.atlas.uv.size(); ++t)
    for (int k = 0; k < 3; ++k) {
      Vec2 a = r.atlas.uv[t][k], b = r.atlas.uv[t][(k + 1) % 3];
      if (std::tie(a.x, a.y) > std::tie(b.x, b.y)) std::swap(a, b);
      ++edge_uses[{r.atlas.chart[t], a.x, a.y, b.x, b.y}];
    }
  std::vector<double> dilated_ratio, solved_ratio;
  for (const auto& [edge, uses] : edge_uses) {
    if (uses != 1) continue;
    const Vec2 a{std::get<1>(edge), std::get<2>(edge)}, b{std::get<3>(edge), std::get<4>(edge)};
    for (int i = 1; i < 16; ++i) {
      const Vec2 uv = a + (b - a) * (i / 16.0);
      const int x = std::min(static_cast<int>(uv.x * res), res - 1), y = std::min(static_cast<int>(uv.y * res), res - 1);
      const double texel = luminance(solved, res, x, y);
      if (!(texel > 0)) continue;  // unlit (conservative coverage always covers the texel under an edge)
      dilated_ratio.push_back(bilinear(exr.pixels, res, uv) / texel);
      solved_ratio.push_back(bilinear(solved, res, uv) / texel);
    }
  }
  if (!dilated_ratio.empty())
    std::printf("%s: %zu chart-edge lookups; bilinear / texel median %.3f, p10 %.3f (undilated: median %.3f, p10 %.3f)\n", name.c_str(),
                dilated_ratio.size(), quantile(dilated_ratio, 0.5), quantile(dilated_ratio, 0.1), quantile(solved_ratio, 0.5),
                quantile(solved_ratio, 0.1));
  return {dilated_ratio, solved_ratio};
}

TEST(Outputs, BilinearLookupsOnTheCornellBoxsChartEdgesReadTheEdgeTexel) {
  const BakeResult r = bake(load_scene_file(cornell_box_path()),
                            parse_settings({"lightmap.resolution=64", "solver.patch_size=4", "solver.stop_residual=0.02"}));
  const auto [dilated, solved] = chart_edge_ratios(r, "cornell");
  ASSERT_GT(dilated.size(), 100u);
  EXPECT_GE(quantile(dilated, 0.5), 0.97);
  EXPECT_GE(quantile(dilated, 0.1), 0.9);
}

// Triangular charts whose edges cross the texel grid at every angle: an icosahedron over a
// floor under a point light, its generated atlas one chart per face.
TEST(Outputs, BilinearLookupsOnSlantedChartEdgesReadTheEdgeTexel) {
  SceneBuilder b;
  const int grey = b.add_material({});
  b.add_quad({-2, 0, 2}, {4, 0, 0}, {0, 0, -4}, grey);
  const double g = (1 + std::sqrt(5.0)) / 2;
  std::vector<Vec3> corners = {{-1, g, 0}, {1, g, 0}, {-1, -g, 0}, {1, -g, 0}, {0, -1, g}, {0, 1, g},
                               {0, -1, -g}, {0, 1, -g}, {g, 0, -1}, {g, 0, 1}, {-g, 0, -1}, {-g, 0, 1}};
  for (Vec3& c : corners) c = c * (0.5 / std::sqrt(1 + g * g)) + Vec3{0, 0.8, 0};
  const std::vector<std::uint32_t> faces = {0, 11, 5, 0, 5, 1, 0, 1, 7, 0, 7, 10, 0, 10, 11, 1, 5, 9, 5, 11, 4, 11, 10, 2, 10, 7, 6, 7, 1, 8,
                                            3, 9, 4, 3, 4, 2, 3, 2, 6, 3, 6, 8, 3, 8, 9, 4, 9, 5, 2, 4, 11, 6, 2, 10, 8, 6, 7, 9, 8, 1};
  b.add_mesh(corners, faces, grey);
  b.add_light({.type = "point", .intensity = 20, .position = {0.7, 2.5, 0.4}});
  const BakeResult r = bake(b.load(), parse_settings({"lightmap.resolution=96", "solver.patch_size=4", "solver.stop_residual=0.02"}));
  EXPECT_GE(r.atlas.chart_count, 21);
  const auto [dilated, solved] = chart_edge_ratios(r, "icosahedron");
  ASSERT_GT(dilated.size(), 300u);
  EXPECT_GE(quantile(dilated, 0.5), 0.97);
  EXPECT_GE(quantile(dilated, 0.1), 0.9);
}

// scene.glb keeps what the input had for an engine: every primitive has TEXCOORD_0 (the input's)
// beside the lightmap's TEXCOORD_1, as the glTF validator wants of indexed semantics, and the
// materials keep their base colour textures, transforms included.
TEST(Outputs, SceneGlbKeepsTheInputsUvsAndTextures) {
  SceneBuilder b;
  MaterialSpec checker{.name = "checker"};
  checker.texture_width = 2;
  checker.texture_height = 2;
  checker.texture_srgb = {200, 30, 30, 30, 200, 30, 30, 30, 200, 250, 250, 250};
  const int textured = b.add_material(checker);
  b.add_quad({-1, 0, 1}, {2, 0, 0}, {0, 0, -2}, b.add_material({}));
  b.add_mesh({{0, 0.2, 0}, {0.5, 0.2, 0}, {0.5, 0.7, 0}, {0, 0.7, 0}}, {0, 1, 2, 0, 2, 3}, textured, {},
             {{0.1, 0.2}, {0.9, 0.2}, {0.9, 0.8}, {0.1, 0.8}});
  b.add_light({.type = "point", .intensity = 5, .position = {0.2, 1.5, 0.5}});
  nlohmann::json j = nlohmann::json::parse(b.gltf_json());
  j["materials"][textured]["pbrMetallicRoughness"]["baseColorTexture"]["extensions"]["KHR_texture_transform"] = {
      {"offset", {0.25, 0.5}}, {"rotation", 0.3}, {"scale", {2, -1}}};
  const std::string text = j.dump();
  const Scene input = load_scene(std::vector<std::uint8_t>(text.begin(), text.end()));
  const BakeResult r = bake(input, parse_settings({"lightmap.resolution=32", "solver.backend=reference", "solver.max_iterations=2"}));
  const fs::path out = fs::temp_directory_path() / ("radbake-sceneglb-" + std::to_string(::getpid()));
  write_outputs(r, out);
  std::ifstream in(out / "scene.glb", std::ios::binary);
  const std::vector<std::uint8_t> glb((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  fs::remove_all(out);

  // Every primitive names TEXCOORD_0 and TEXCOORD_1.
  std::uint32_t json_length;
  std::memcpy(&json_length, glb.data() + 12, 4);
  const nlohmann::json doc = nlohmann::json::parse(glb.begin() + 20, glb.begin() + 20 + json_length);
  for (const auto& prim : doc["meshes"][0]["primitives"]) {
    EXPECT_TRUE(prim["attributes"].contains("TEXCOORD_0")) << prim.dump();
    EXPECT_TRUE(prim["attributes"].contains("TEXCOORD_1")) << prim.dump();
  }
  // Read back, the textured triangles have the input's UVs and the same texture and transform.
  const Scene back = load_scene(glb);
  int checked = 0;
  for (const Triangle& t : back.triangles) {
    const Material& m = back.materials[t.material];
    if (m.name != "checker") continue;
    ASSERT_TRUE(t.has_uv0);
    for (int k = 0; k < 3; ++k) {
      EXPECT_TRUE(std::abs(t.uv0[k].x - 0.1) < 1e-6 || std::abs(t.uv0[k].x - 0.9) < 1e-6) << t.uv0[k].x;
      EXPECT_TRUE(std::abs(t.uv0[k].y - 0.2) < 1e-6 || std::abs(t.uv0[k].y - 0.8) < 1e-6) << t.uv0[k].y;
    }
    ASSERT_GE(m.base_color_texture.texture, 0);
    const Texture& tex = back.textures[m.base_color_texture.texture];
    const Texture& original = input.textures[0];
    ASSERT_EQ(tex.rgb.size(), original.rgb.size());
    for (std::size_t i = 0; i < tex.rgb.size(); ++i) EXPECT_NEAR(tex.rgb[i], original.rgb[i], 1e-3) << i;
    for (int e = 0; e < 6; ++e)
      EXPECT_NEAR(m.base_color_texture.uv_transform[e], input.materials[textured].base_color_texture.uv_transform[e], 1e-9) << e;
    ++checked;
  }
  EXPECT_EQ(checked, 2);
}

}  // namespace
}  // namespace radbake::test
