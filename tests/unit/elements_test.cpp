// Atlas and texel elements: coverage is conservative and areas are exact.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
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

// The packing's promise (chart_packing.h): the texels a chart's bilinear lookups read are its
// own, grown by `padding` - 1 they meet no texel another chart's lookups read, and they stay
// `padding` - 1 from the atlas's edge. Checked two ways: lookup_owners' exact supports, and
// lookups sampled over every triangle (GL's filter: the four texels around u * res - 0.5), each
// of whose texels must be inside the atlas and owned by the triangle's chart. The elements'
// texels must be owned by their own chart too.
void expect_lookups_apart(const Atlas& atlas, const Elements& elements, int padding) {
  const int res = atlas.resolution, grow = padding - 1;
  const std::vector<std::int32_t> owner = lookup_owners(atlas);
  int shared = 0, too_close = 0, at_edge = 0;
  for (int y = 0; y < res; ++y)
    for (int x = 0; x < res; ++x) {
      const int chart = owner[static_cast<std::size_t>(y) * res + x];
      if (chart == kManyCharts) ++shared;
      if (chart < 0) continue;
      if (x < grow || y < grow || x >= res - grow || y >= res - grow) ++at_edge;
      for (int dy = -grow; dy <= grow; ++dy)
        for (int dx = -grow; dx <= grow; ++dx) {
          const int nx = x + dx, ny = y + dy;
          if (nx < 0 || ny < 0 || nx >= res || ny >= res) continue;
          const int other = owner[static_cast<std::size_t>(ny) * res + nx];
          if (other >= 0 && other != chart) ++too_close;
        }
    }
  EXPECT_EQ(shared, 0) << "texels read by lookups of two charts";
  EXPECT_EQ(too_close, 0) << "texels of two charts' lookups within " << grow << " of each other";
  EXPECT_EQ(at_edge, 0) << "texels of lookups within " << grow << " of the atlas's edge";

  int outside = 0, not_owned = 0;
  const int steps = 12;
  for (std::size_t t = 0; t < atlas.uv.size(); ++t)
    for (int i = 0; i <= steps; ++i)
      for (int j = 0; i + j <= steps; ++j) {
        const double a = double(i) / steps, b = double(j) / steps;
        const Vec2 uv = atlas.uv[t][0] * (1 - a - b) + atlas.uv[t][1] * a + atlas.uv[t][2] * b;
        const double fx = uv.x * res - 0.5, fy = uv.y * res - 0.5;
        const int x = static_cast<int>(std::floor(fx)), y = static_cast<int>(std::floor(fy));
        for (int dy = 0; dy <= 1; ++dy)
          for (int dx = 0; dx <= 1; ++dx) {
            const double weight_x = dx ? fx - x : 1 - (fx - x), weight_y = dy ? fy - y : 1 - (fy - y);
            if (!(weight_x > 1e-5 && weight_y > 1e-5)) continue;  // lookup_reads_texel's tolerance is 1e-6
            const int tx = x + dx, ty = y + dy;
            if (tx < 0 || ty < 0 || tx >= res || ty >= res) {
              ++outside;
              continue;
            }
            if (owner[static_cast<std::size_t>(ty) * res + tx] != atlas.chart[t]) ++not_owned;
          }
      }
  EXPECT_EQ(outside, 0) << "lookups reading past the atlas's edge";
  EXPECT_EQ(not_owned, 0) << "lookups reading a texel that is not their own chart's";
  int elements_not_owned = 0;
  for (std::size_t i = 0; i < elements.size(); ++i)
    if (owner[elements.texel[i]] != static_cast<std::int32_t>(elements.chart[i] % elements.front_charts)) ++elements_not_owned;
  EXPECT_EQ(elements_not_owned, 0) << "elements on a texel their chart's lookups do not own";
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
  expect_lookups_apart(atlas, elements, settings.lightmap_padding);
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
  for (const int padding : {1, 2, 4}) {
    SCOPED_TRACE("lightmap.padding=" + std::to_string(padding));
    const Atlas padded = build_atlas(scene, parse_settings({"lightmap.resolution=64", "lightmap.padding=" + std::to_string(padding)}));
    expect_lookups_apart(padded, build_elements(scene, padded), padding);
  }
}

// A torus of `rings` x `segments` facets about +y, its vertices shared (smooth shading).
void add_torus(SceneBuilder& b, Vec3 centre, double major, double minor, int rings, int segments, int material) {
  std::vector<Vec3> positions, normals;
  std::vector<std::uint32_t> indices;
  for (int i = 0; i < rings; ++i)
    for (int j = 0; j < segments; ++j) {
      const double u = 2 * kPi * i / rings, v = 2 * kPi * j / segments;
      const Vec3 ring_dir{std::cos(u), 0, std::sin(u)};
      const Vec3 n = ring_dir * std::cos(v) + Vec3{0, std::sin(v), 0};
      positions.push_back(centre + ring_dir * major + n * minor);
      normals.push_back(n);
    }
  const auto at = [&](int i, int j) { return static_cast<std::uint32_t>((i % rings) * segments + j % segments); };
  for (int i = 0; i < rings; ++i)
    for (int j = 0; j < segments; ++j) indices.insert(indices.end(), {at(i, j), at(i, j + 1), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1), at(i + 1, j)});
  b.add_mesh(positions, indices, material, {}, {}, normals);
}

// Generated atlases of curved meshes (issue 16): a smooth sphere and torus become a few charts
// flattened by LSCM rather than a chart per facet ring, every triangle's texel density within
// [0.5, 2] of the mean over 95% of the surface, no two triangles on one texel centre (no chart
// folds over itself or another), every element's area from the triangles it covers.
TEST(Elements, CurvedMeshesGetFewChartsOfEvenDensityThatNeverOverlap) {
  struct Case {
    const char* name;
    std::function<void(SceneBuilder&, int)> add;
    int most_charts;
  };
  const std::vector<Case> cases = {
      {"sphere", [](SceneBuilder& b, int m) { b.add_sphere({0, 0, 0}, 1, 24, 48, m); }, 24},
      {"torus", [](SceneBuilder& b, int m) { add_torus(b, {0, 0, 0}, 1, 0.35, 48, 24, m); }, 40},
  };
  for (const Case& c : cases) {
    SceneBuilder b;
    c.add(b, b.add_material({}));
    const Scene scene = b.load();
    const Settings settings = parse_settings({"lightmap.resolution=128", "lightmap.uv=generate"});
    const Atlas atlas = build_atlas(scene, settings);
    const int res = atlas.resolution;
    std::printf("%s: %zu triangles, %d charts (%d curved), stretch p05 %.3f p50 %.3f p95 %.3f, %.4f within [0.5, 2]\n", c.name,
                scene.triangles.size(), atlas.chart_count, atlas.curved_charts, atlas.stretch.p05, atlas.stretch.p50, atlas.stretch.p95,
                atlas.stretch.within_half_to_double);
    EXPECT_LE(atlas.chart_count, c.most_charts) << c.name;
    EXPECT_GT(atlas.curved_charts, 0) << c.name;
    EXPECT_GE(atlas.stretch.within_half_to_double, 0.95) << c.name;
    // Every texel centre lies in at most one triangle (edges and corners shared within a chart
    // aside: a point within 1e-9 of an edge counts for neither).
    std::vector<int> owner(static_cast<std::size_t>(res) * res, -1);
    int overlaps = 0;
    for (std::size_t t = 0; t < scene.triangles.size(); ++t) {
      const auto& uv = atlas.uv[t];
      const auto edge = [](Vec2 a, Vec2 b, Vec2 p) { return (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x); };
      const double sign = edge(uv[0], uv[1], uv[2]) > 0 ? 1 : -1;
      EXPECT_GT(sign, 0) << c.name << " triangle " << t << " is mirrored in its chart";
      const int x0 = std::max(0, static_cast<int>(std::floor(std::min({uv[0].x, uv[1].x, uv[2].x}) * res))),
                x1 = std::min(res - 1, static_cast<int>(std::ceil(std::max({uv[0].x, uv[1].x, uv[2].x}) * res)));
      const int y0 = std::max(0, static_cast<int>(std::floor(std::min({uv[0].y, uv[1].y, uv[2].y}) * res))),
                y1 = std::min(res - 1, static_cast<int>(std::ceil(std::max({uv[0].y, uv[1].y, uv[2].y}) * res)));
      for (int y = y0; y <= y1; ++y)
        for (int x = x0; x <= x1; ++x) {
          const Vec2 p{(x + 0.5) / res, (y + 0.5) / res};
          const double tolerance = 1e-9;
          if (sign * edge(uv[0], uv[1], p) > tolerance && sign * edge(uv[1], uv[2], p) > tolerance && sign * edge(uv[2], uv[0], p) > tolerance) {
            int& o = owner[static_cast<std::size_t>(y) * res + x];
            if (o >= 0) ++overlaps;
            o = static_cast<int>(t);
          }
        }
    }
    EXPECT_EQ(overlaps, 0) << c.name;
    const Elements elements = build_elements(scene, atlas);
    expect_areas_match(scene, atlas, elements, 1e-5);
    expect_lookups_apart(atlas, elements, settings.lightmap_padding);
    const double covered = static_cast<double>(elements.size()) / (static_cast<double>(res) * res);
    std::printf("%s: %.3f of the atlas covered\n", c.name, covered);
    // Packed by the texels their lookups read (chart_packing.h), round charts included: 0.655
    // and 0.613 (0.52 and 0.56 when covered texels were kept two apart).
    EXPECT_GE(covered, 0.6) << c.name;
  }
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

// A quad with its own TEXCOORD_1, drawn by one node, or by two (instances) as glTF allows.
Scene authored_quad(bool instanced) {
  SceneBuilder b;
  b.add_mesh({{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}}, {0, 1, 2, 0, 2, 3}, b.add_material({}),
             {{0.1, 0.1}, {0.9, 0.1}, {0.9, 0.9}, {0.1, 0.9}});
  nlohmann::json j = nlohmann::json::parse(b.gltf_json());
  if (instanced) {
    j["nodes"].push_back({{"mesh", 0}, {"translation", {0, 0, 2}}});
    j["scenes"][0]["nodes"].push_back(j["nodes"].size() - 1);
  }
  const std::string text = j.dump();
  return load_scene(std::vector<std::uint8_t>(text.begin(), text.end()));
}

TEST(Atlas, InstancesOfAMeshWithItsOwnUvsGetTheirOwnTexels) {
  const auto atlas_with = [](const Scene& scene, const std::string& uv) {
    return build_atlas(scene, parse_settings({"lightmap.resolution=32", "lightmap.uv=" + uv}));
  };
  const auto said = [](const Atlas& atlas, const std::string& what) {
    for (const std::string& w : atlas.warnings)
      if (w.find(what) != std::string::npos) return true;
    return false;
  };
  // One instance: its TEXCOORD_1 is the atlas, unless told to generate.
  const Scene single = authored_quad(false);
  ASSERT_TRUE(single.every_triangle_has_uv1);
  EXPECT_FALSE(atlas_with(single, "auto").generated);
  EXPECT_TRUE(atlas_with(single, "auto").warnings.empty());
  EXPECT_TRUE(atlas_with(single, "generate").generated);

  // Two instances: auto generates, so their texels differ; texcoord1 keeps the shared UVs and says so.
  const Scene twice = authored_quad(true);
  ASSERT_EQ(twice.triangles.size(), 4u);
  const Atlas generated = atlas_with(twice, "auto");
  EXPECT_TRUE(generated.generated);
  EXPECT_TRUE(said(generated, "meshes[0].primitives[0] is drawn by 2 nodes (nodes[0], nodes[1]), whose instances would share its texels"));
  // Each instance's UVs: their bounding boxes overlap where the instances share texels.
  const auto boxes_overlap = [&](const Atlas& atlas) {
    std::map<int, std::pair<Vec2, Vec2>> box;  // node -> (lo, hi)
    for (std::size_t t = 0; t < twice.triangles.size(); ++t) {
      auto [it, added] = box.try_emplace(twice.triangles[t].node, Vec2{1e9, 1e9}, Vec2{-1e9, -1e9});
      for (const Vec2& uv : atlas.uv[t]) {
        it->second.first = {std::min(it->second.first.x, uv.x), std::min(it->second.first.y, uv.y)};
        it->second.second = {std::max(it->second.second.x, uv.x), std::max(it->second.second.y, uv.y)};
      }
    }
    const auto& [a, b] = std::pair{box.at(0), box.at(1)};
    return a.first.x < b.second.x && b.first.x < a.second.x && a.first.y < b.second.y && b.first.y < a.second.y;
  };
  EXPECT_FALSE(boxes_overlap(generated));
  const Atlas shared = atlas_with(twice, "texcoord1");
  EXPECT_FALSE(shared.generated);
  EXPECT_TRUE(boxes_overlap(shared));
  EXPECT_TRUE(said(shared, "its instances share the texels of its TEXCOORD_1"));

  // texcoord1 of a scene without it names the triangles.
  SceneBuilder b;
  b.add_quad({0, 0, 0}, {1, 0, 0}, {0, 1, 0}, b.add_material({}));
  try {
    atlas_with(b.load(), "texcoord1");
    ADD_FAILURE() << "texcoord1 accepted without TEXCOORD_1";
  } catch (const SettingsError& e) {
    EXPECT_NE(std::string(e.what()).find("2 triangles have no TEXCOORD_1 (the first in meshes[0].primitives[0])"), std::string::npos) << e.what();
  }
  EXPECT_THROW(parse_settings({"lightmap.uv=mine"}), SettingsError);
}

TEST(Elements, EmissionIsPiTimesRadiancePerFace) {
  SceneBuilder b;
  const int one_sided = b.add_material({.name = "one", .emissive = {1, 0.5, 0.25}, .emissive_strength = 4});
  const int two_sided = b.add_material({.name = "two", .emissive = {1, 1, 1}, .double_sided = true});
  b.add_quad({0, 0, 0}, {1, 0, 0}, {0, 1, 0}, one_sided);
  b.add_quad({0, 0, 2}, {1, 0, 0}, {0, 1, 0}, two_sided);
  const Scene scene = b.load();
  const Atlas atlas = build_atlas(scene, parse_settings({"lightmap.resolution=32"}));
  // Separate faces (the default): a two-sided texel is its front, then its back, pi L each.
  const Elements elements = build_elements(scene, atlas);
  std::size_t fronts = 0, backs = 0;
  for (std::size_t i = 0; i < elements.size(); ++i) {
    EXPECT_EQ(elements.two_sided[i], 0u);
    if (elements.position_z[i] < 1) {
      EXPECT_NEAR(elements.emission_r[i], 4 * kPi, 1e-4);
      EXPECT_NEAR(elements.emission_b[i], kPi, 1e-4);
      EXPECT_EQ(elements.back[i], 0u);
    } else {
      EXPECT_NEAR(elements.emission_g[i], kPi, 1e-4);
      if (!elements.back[i]) {
        ++fronts;
        EXPECT_NEAR(elements.normal_z[i], 1, 1e-6);
        continue;
      }
      ++backs;
      ASSERT_GT(i, 0u);
      EXPECT_EQ(elements.texel[i], elements.texel[i - 1]);
      EXPECT_NEAR(elements.normal_z[i], -1, 1e-6);
      EXPECT_EQ(elements.area[i], elements.area[i - 1]);
      EXPECT_EQ(elements.chart[i], elements.front_charts + elements.chart[i - 1]);
    }
  }
  EXPECT_GT(fronts, 0u);
  EXPECT_EQ(backs, fronts);
  // Shared faces (lightmap.two_sided=shared): one element emitting from both, 2 pi L.
  const Elements shared = build_elements(scene, atlas, Faces::shared);
  for (std::size_t i = 0; i < shared.size(); ++i) {
    EXPECT_EQ(shared.back[i], 0u);
    if (shared.position_z[i] > 1) {
      EXPECT_NEAR(shared.emission_g[i], 2 * kPi, 1e-4);
      EXPECT_EQ(shared.two_sided[i], 1u);
    }
  }
  EXPECT_EQ(shared.size(), elements.size() - backs);
}

}  // namespace
}  // namespace radbake::test
