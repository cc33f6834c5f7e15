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
#include <set>
#include <string>
#include <tuple>
#include <unistd.h>
#include <vector>

#include <nlohmann/json.hpp>
#include <tiny_gltf.h>

#include "bake_helpers.h"
#include "elements.h"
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
// `may_change`: covered texels the seams' stitching may move (under a seam's lookups); every
// other covered texel must keep the solver's value exactly.
std::pair<std::vector<double>, std::vector<double>> chart_edge_ratios(const BakeResult& r, const std::string& name,
                                                                      const std::set<std::size_t>& may_change = {}) {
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
      if (!may_change.count(p))
        for (int c = 0; c < 3; ++c) EXPECT_EQ(exr.pixels[p * 4 + c], solved[p * 4 + c]) << name << " texel " << p;
    } else if (exr.pixels[p * 4] > 0) {
      ++filled;
    }
  }
  EXPECT_EQ(covered, static_cast<int>(r.elements.size()));
  EXPECT_GT(filled, 0);

  // An empty texel that one chart's lookups read holds a mean of that chart's covered
  // neighbours, never of another's, though the packing lets another chart's texels touch it.
  const std::vector<std::int32_t> owner = lookup_owners(r.atlas);
  std::vector<std::int32_t> chart_at(solved.size() / 4, kNoChart);
  for (std::size_t i = 0; i < r.elements.size(); ++i)
    chart_at[r.elements.texel[i]] = static_cast<std::int32_t>(r.elements.chart[i] % r.elements.front_charts);
  int owned_dilated = 0, beside_another = 0, out_of_range = 0;
  for (int y = 0; y < res; ++y)
    for (int x = 0; x < res; ++x) {
      const std::size_t p = static_cast<std::size_t>(y) * res + x;
      if (solved[p * 4 + 3] > 0 || owner[p] < 0 || may_change.count(p)) continue;
      float low[3] = {INFINITY, INFINITY, INFINITY}, high[3] = {-INFINITY, -INFINITY, -INFINITY};
      bool own_neighbour = false, other_neighbour = false;
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const int nx = x + dx, ny = y + dy;
          if (nx < 0 || ny < 0 || nx >= res || ny >= res) continue;
          const std::size_t q = static_cast<std::size_t>(ny) * res + nx;
          if (chart_at[q] == kNoChart) continue;
          if (chart_at[q] != owner[p]) {
            other_neighbour = true;
            continue;
          }
          own_neighbour = true;
          for (int c = 0; c < 3; ++c) low[c] = std::min(low[c], solved[q * 4 + c]), high[c] = std::max(high[c], solved[q * 4 + c]);
        }
      if (!own_neighbour) continue;
      ++owned_dilated, beside_another += other_neighbour ? 1 : 0;
      for (int c = 0; c < 3; ++c)
        if (!(exr.pixels[p * 4 + c] >= low[c] * (1 - 1e-6f) && exr.pixels[p * 4 + c] <= high[c] * (1 + 1e-6f))) ++out_of_range;
    }
  EXPECT_GT(owned_dilated, 0) << name;
  EXPECT_EQ(out_of_range, 0) << name << ": dilated texels outside their own chart's neighbours' range";
  std::printf("%s: %d dilated texels read by one chart's lookups, %d of them beside another chart's texels\n", name.c_str(), owned_dilated,
              beside_another);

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
// floor under a point light, its generated atlas one chart per face (chart_angle_deg=5: no
// two faces of it lie that close; at 128^2 a face is some 100 texels, too large to be joined to
// its neighbours as a small chart).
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
  const BakeResult r = bake(b.load(), parse_settings({"lightmap.resolution=128", "lightmap.chart_angle_deg=5", "solver.patch_size=4",
                                                      "solver.stop_residual=0.02"}));
  EXPECT_GE(r.atlas.chart_count, 21);
  const auto [dilated, solved] = chart_edge_ratios(r, "icosahedron");
  ASSERT_GT(dilated.size(), 300u);
  EXPECT_GE(quantile(dilated, 0.5), 0.97);
  EXPECT_GE(quantile(dilated, 0.1), 0.9);
}

// The 3D seams of an atlas: edges where two triangles of different charts meet (welded to a
// micrometre: the sphere's poles are one point up to rounding), as each side's UVs of the edge's
// two ends.
struct Seam {
  Vec2 a_p, a_q, b_p, b_q;
};
std::vector<Seam> chart_seams(const BakeResult& r) {
  using Key = std::tuple<long long, long long, long long>;
  std::map<std::pair<Key, Key>, std::vector<std::pair<std::size_t, int>>> edges;
  auto key = [](Vec3 p) { return Key{std::llround(p.x * 1e6), std::llround(p.y * 1e6), std::llround(p.z * 1e6)}; };
  for (std::size_t t = 0; t < r.scene.triangles.size(); ++t)
    for (int k = 0; k < 3; ++k) {
      auto p = key(r.scene.triangles[t].position[k]), q = key(r.scene.triangles[t].position[(k + 1) % 3]);
      edges[{std::min(p, q), std::max(p, q)}].push_back({t, k});
    }
  std::vector<Seam> seams;
  for (const auto& [edge, sides] : edges) {
    if (sides.size() != 2) continue;
    const auto [ta, ka] = sides[0];
    const auto [tb, kb] = sides[1];
    if (r.atlas.chart[ta] == r.atlas.chart[tb]) continue;
    // Triangle a runs P -> Q along its edge; b, facing the same way, runs Q -> P.
    seams.push_back({r.atlas.uv[ta][ka], r.atlas.uv[ta][(ka + 1) % 3], r.atlas.uv[tb][(kb + 1) % 3], r.atlas.uv[tb][kb]});
  }
  return seams;
}

// The lookups across every seam at 7 points along it: |a - b| / mean(a, b), where the mean is
// over 5% of the mean covered texel.
std::vector<double> seam_differences(const std::vector<float>& image, int res, const std::vector<Seam>& seams, double mean_texel) {
  std::vector<double> differences;
  for (const Seam& s : seams)
    for (int i = 1; i < 8; ++i) {
      const double t = i / 8.0;
      const Vec2 a = s.a_p + (s.a_q - s.a_p) * t, b = s.b_p + (s.b_q - s.b_p) * t;
      const double la = bilinear(image, res, a), lb = bilinear(image, res, b), mean = (la + lb) / 2;
      if (mean > 0.05 * mean_texel) differences.push_back(std::abs(la - lb) / mean);
    }
  return differences;
}

// Every texel a bilinear lookup anywhere on a seam reads (both sides, a lookup every tenth of a texel).
std::set<std::size_t> seam_footprints(const std::vector<Seam>& seams, int res) {
  std::set<std::size_t> texels;
  for (const Seam& s : seams)
    for (const auto& [p, q] : {std::pair{s.a_p, s.a_q}, std::pair{s.b_p, s.b_q}}) {
      // Dense enough to meet every footprint an edge crossing a texel corner at a slant has.
      const int steps = static_cast<int>(std::ceil(length(q - p) * res * 1000)) + 1;
      for (int i = 0; i <= steps; ++i) {
        const Vec2 uv = p + (q - p) * (static_cast<double>(i) / steps);
        const int x = static_cast<int>(std::floor(uv.x * res - 0.5)), y = static_cast<int>(std::floor(uv.y * res - 0.5));
        for (int dy = 0; dy < 2; ++dy)
          for (int dx = 0; dx < 2; ++dx)
            texels.insert(static_cast<std::size_t>(std::clamp(y + dy, 0, res - 1)) * res + std::clamp(x + dx, 0, res - 1));
      }
    }
  return texels;
}

// A smooth sphere (its NORMALs shared at every vertex) over a floor, under a lamp and a sky, its
// generated atlas cut into charts of 20 degrees: every chart border on the sphere is a seam
// where the light goes on smoothly. Stitched, the two sides' bilinear lookups differ by at most
// 2% (issue 15 item 5); unstitched (lightmap.stitch_seams=off) they do not, so the test can fail.
// Chart-edge lookups still read their edge texel, and covered texels away from the seams keep the
// solver's values.
TEST(Outputs, LookupsAcrossASmoothSpheresSeamsAgree) {
  SceneBuilder b;
  const int grey = b.add_material({});
  b.add_quad({-2, 0, 2}, {4, 0, 0}, {0, 0, -4}, grey);
  b.add_sphere({0, 0.9, 0}, 0.6, 24, 48, grey);
  b.add_light({.type = "point", .intensity = 20, .position = {1.2, 2.6, 0.8}});
  const std::vector<std::string> settings = {"lightmap.resolution=256", "lightmap.chart_angle_deg=20", "environment=0.3",
                                             "solver.patch_size=4", "solver.stop_residual=0.02"};
  const BakeResult r = bake(b.load(), parse_settings(settings));
  const int res = r.elements.atlas_resolution;
  const std::vector<Seam> seams = chart_seams(r);
  std::printf("sphere: %d charts, %zu seam edges\n", r.atlas.chart_count, seams.size());
  ASSERT_GT(seams.size(), 200u);

  const std::vector<float> solved = atlas_image(r.elements, r.solution.irradiance);
  double sum = 0;
  int covered = 0;
  for (std::size_t p = 0; p < solved.size() / 4; ++p)
    if (solved[p * 4 + 3] > 0) sum += luminance(solved, res, static_cast<int>(p % res), static_cast<int>(p / res)), ++covered;
  const double mean_texel = sum / covered;

  auto written = [&](const BakeResult& result, const std::string& name) {
    const fs::path out = fs::temp_directory_path() / ("radbake-seams-" + name + "-" + std::to_string(::getpid()));
    write_outputs(result, out);
    const image::RgbaImage exr = image::read_exr(out / "irradiance.exr");
    std::ifstream in(out / "report.json");
    const nlohmann::json report = nlohmann::json::parse(in);
    fs::remove_all(out);
    return std::make_pair(exr.pixels, report);
  };
  const auto [stitched, report] = written(r, "on");
  const std::vector<double> after = seam_differences(stitched, res, seams, mean_texel);
  BakeResult unstitched = r;
  unstitched.settings.lightmap_stitch_seams = false;
  const std::vector<double> before = seam_differences(written(unstitched, "off").first, res, seams, mean_texel);
  std::printf("sphere seams: %zu lookups; |a - b| / mean median %.4f, p95 %.4f, max %.4f (unstitched: median %.4f, p95 %.4f, max %.4f)\n",
              after.size(), quantile(after, 0.5), quantile(after, 0.95), quantile(after, 1), quantile(before, 0.5),
              quantile(before, 0.95), quantile(before, 1));
  std::printf("report seams: %s\n", report["seams"].dump().c_str());
  ASSERT_GT(after.size(), 1000u);
  EXPECT_LE(quantile(after, 1), 0.02);
  EXPECT_GT(quantile(before, 0.95), 0.02);
  EXPECT_EQ(report["seams"]["edges"].get<std::size_t>(), seams.size());

  // Covered texels that no seam lookup reads keep the solver's values; chart-edge lookups still
  // read their edge texel.
  const auto [dilated, undilated] = chart_edge_ratios(r, "sphere", seam_footprints(seams, res));
  ASSERT_GT(dilated.size(), 1000u);
  EXPECT_GE(quantile(dilated, 0.5), 0.97);
  EXPECT_GE(quantile(dilated, 0.1), 0.9);
}

// The scene.glb write_outputs writes for `r`, and a GLB's JSON chunk.
std::vector<std::uint8_t> written_scene_glb(const BakeResult& r, const std::string& name) {
  const fs::path out = fs::temp_directory_path() / ("radbake-" + name + "-" + std::to_string(::getpid()));
  write_outputs(r, out);
  std::ifstream in(out / "scene.glb", std::ios::binary);
  std::vector<std::uint8_t> glb((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  fs::remove_all(out);
  return glb;
}

nlohmann::json glb_json(const std::vector<std::uint8_t>& glb) {
  std::uint32_t json_length;
  std::memcpy(&json_length, glb.data() + 12, 4);
  return nlohmann::json::parse(glb.begin() + 20, glb.begin() + 20 + json_length);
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
  const std::vector<std::uint8_t> glb = written_scene_glb(r, "sceneglb");

  // Every primitive names TEXCOORD_0 and TEXCOORD_1.
  const nlohmann::json doc = glb_json(glb);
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

// scene.glb keeps the input's node tree: names, local transforms and parents as they were, each
// node's vertices in its own space. An instanced mesh (drawn by two nodes, one of them mirrored and
// under a rotated, scaled parent) becomes a mesh per node, each with its own lightmap UVs, and
// read back every triangle lies where the bake had it, facing the same way, with its lightmap UVs,
// and the lamp is on its node again.
TEST(Outputs, SceneGlbKeepsTheNodeTreeAndGivesEveryInstanceItsOwnMesh) {
  SceneBuilder b;
  const int grey = b.add_material({});
  b.add_quad({-2, 0, 2}, {4, 0, 0}, {0, 0, -4}, grey);
  b.add_sphere({0, 0, 0}, 0.3, 6, 12, grey);
  b.add_light({.type = "point", .intensity = 10, .position = {0, 3, 0}});
  nlohmann::json j = nlohmann::json::parse(b.gltf_json());
  // nodes: 0 floor, 1 sphere, 2 light. Node 1 moves under a new parent; node 4 is a second,
  // mirrored instance of the sphere's mesh beside it.
  j["nodes"][1]["name"] = "ball";
  j["nodes"][1]["translation"] = {0.5, 0.2, 0};
  j["nodes"].push_back({{"name", "group"}, {"translation", {0, 0.6, 0}}, {"rotation", {0, 0.3826834, 0, 0.9238795}},
                        {"scale", {1.5, 1, 1}}, {"children", {1, 4}}});
  j["nodes"].push_back({{"name", "mirrored ball"}, {"mesh", j["nodes"][1]["mesh"]}, {"translation", {-0.6, 0.2, 0}}, {"scale", {-1, 1, 1}}});
  j["scenes"][0]["nodes"] = {0, 3, 2};
  const std::string text = j.dump();
  const Scene input = load_scene(std::vector<std::uint8_t>(text.begin(), text.end()));
  const BakeResult r = bake(input, parse_settings({"lightmap.resolution=64", "solver.backend=reference", "solver.max_iterations=2"}));
  ASSERT_TRUE(r.atlas.generated);  // two nodes draw one mesh: the atlas is generated, each its own charts
  const std::vector<std::uint8_t> glb = written_scene_glb(r, "nodes");
  const nlohmann::json doc = glb_json(glb);

  // The tree: the same names under the same parents, the same local transforms.
  std::map<std::string, nlohmann::json> by_name;
  for (const auto& node : doc["nodes"]) by_name[node.value("name", "")] = node;
  ASSERT_TRUE(by_name.count("group") && by_name.count("ball") && by_name.count("mirrored ball")) << doc["nodes"].dump();
  std::set<std::string> children;
  for (int child : by_name["group"]["children"]) children.insert(doc["nodes"][child].value("name", ""));
  EXPECT_EQ(children, (std::set<std::string>{"ball", "mirrored ball"}));
  EXPECT_EQ(doc["scenes"][0]["nodes"].size(), 3u);
  const SceneNode* group = nullptr;
  for (const SceneNode& n : input.nodes) group = n.name == "group" ? &n : group;
  ASSERT_NE(group, nullptr);
  // Written as the input gave it, translation and rotation (an animation may target only those).
  EXPECT_FALSE(by_name["group"].contains("matrix"));
  EXPECT_EQ(by_name["group"]["translation"].get<std::vector<double>>(), (std::vector<double>{0, 0.6, 0}));
  EXPECT_EQ(by_name["group"]["rotation"].get<std::vector<double>>(), (std::vector<double>{0, 0.3826834, 0, 0.9238795}));
  EXPECT_EQ(group->translation, (std::vector<double>{0, 0.6, 0}));
  // An instance each: two meshes, not one drawn twice.
  const int ball_mesh = by_name["ball"]["mesh"], mirrored_mesh = by_name["mirrored ball"]["mesh"];
  EXPECT_NE(ball_mesh, mirrored_mesh);

  // Read back: the same triangles in world space, facing the same way, with the bake's lightmap UVs.
  const Scene back = load_scene(glb);
  ASSERT_EQ(back.triangles.size(), r.scene.triangles.size());
  std::map<std::tuple<long, long, long>, std::size_t> by_centroid;
  auto key = [](const Triangle& t) {
    const Vec3 c = (t.position[0] + t.position[1] + t.position[2]) / 3.0;
    return std::make_tuple(std::lround(c.x * 1e4), std::lround(c.y * 1e4), std::lround(c.z * 1e4));
  };
  for (std::size_t t = 0; t < r.scene.triangles.size(); ++t) by_centroid[key(r.scene.triangles[t])] = t;
  int matched = 0;
  for (const Triangle& t : back.triangles) {
    const auto it = by_centroid.find(key(t));
    if (it == by_centroid.end()) continue;
    const Triangle& original = r.scene.triangles[it->second];
    ++matched;
    EXPECT_GT(dot(t.normal(), original.normal()), 0.9999);
    ASSERT_TRUE(t.has_uv1);
    // The corners may start at another vertex: compare the UV of each corner found by position.
    for (int k = 0; k < 3; ++k)
      for (int m = 0; m < 3; ++m)
        if (length(t.position[k] - original.position[m]) < 1e-5) EXPECT_LT(length(t.uv1[k] - r.atlas.uv[it->second][m]), 1e-6);
  }
  EXPECT_EQ(matched, static_cast<int>(r.scene.triangles.size()));
  // The lamp is back on its node, as the file gave it.
  ASSERT_EQ(back.lights.size(), 1u);
  EXPECT_EQ(back.lights[0].gltf_intensity, 10);
  EXPECT_LT(length(back.lights[0].position - Vec3{0, 3, 0}), 1e-6);
  EXPECT_EQ(doc["extensions"]["KHR_lights_punctual"]["lights"][0]["type"], "point");
}

// scene.glb writes back the vertex attributes the bake does not use, as the file had them:
// TANGENT, COLOR_0, TEXCOORD_2 and an application's _WEIGHT, vertex by vertex. One it cannot
// read as floats (a plain integer _ID) is left out with a warning, and the scene still bakes.
TEST(Outputs, SceneGlbKeepsTheInputsOtherVertexAttributes) {
  SceneBuilder b;
  b.add_mesh({{0, 0, 0}, {1, 0, 0}, {1, 0, -1}, {0, 0, -1}}, {0, 1, 2, 0, 2, 3}, b.add_material({}));
  const std::vector<float> tangent = {1, 0, 0, 1, 1, 0, 0, 1, 1, 0, 0, -1, 1, 0, 0, -1};
  const std::vector<float> colour = {1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 1, 1};
  const std::vector<float> uv2 = {0, 0, 0.5f, 0, 0.5f, 0.5f, 0, 0.5f};
  const std::vector<float> weight = {0.1f, 0.2f, 0.3f, 0.4f};
  b.add_attribute("TANGENT", 4, tangent);
  b.add_attribute("COLOR_0", 3, colour);
  b.add_attribute("TEXCOORD_2", 2, uv2);
  b.add_attribute("_WEIGHT", 1, weight);
  b.add_attribute("_ID", 1, {1, 2, 3, 4});
  b.add_light({.type = "point", .intensity = 1, .position = {0.5, 1, -0.5}});
  nlohmann::json j = nlohmann::json::parse(b.gltf_json());
  const int id = j["meshes"][0]["primitives"][0]["attributes"]["_ID"];
  j["accessors"][id]["componentType"] = TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT;  // integers, not normalized
  const std::string text = j.dump();
  const Scene input = load_scene(std::vector<std::uint8_t>(text.begin(), text.end()));
  bool warned = false;
  for (const std::string& w : input.report.warnings) warned = warned || (w.find("_ID") != std::string::npos && w.find("scene.glb leaves it out") != std::string::npos);
  EXPECT_TRUE(warned);
  const BakeResult r = bake(input, parse_settings({"lightmap.resolution=16", "solver.backend=reference", "solver.max_iterations=1"}));
  const std::vector<std::uint8_t> glb = written_scene_glb(r, "attributes");
  // Read the written primitive's accessors back with tinygltf and compare vertex by vertex (by position).
  tinygltf::Model model;
  tinygltf::TinyGLTF reader;
  std::string err, warn;
  ASSERT_TRUE(reader.LoadBinaryFromMemory(&model, &err, &warn, glb.data(), static_cast<unsigned>(glb.size()))) << err;
  ASSERT_EQ(model.meshes.size(), 1u);
  const tinygltf::Primitive& prim = model.meshes[0].primitives[0];
  EXPECT_FALSE(prim.attributes.contains("_ID"));
  const auto floats = [&](const std::string& name) {
    const tinygltf::Accessor& a = model.accessors[prim.attributes.at(name)];
    const tinygltf::BufferView& v = model.bufferViews[a.bufferView];
    const int n = tinygltf::GetNumComponentsInType(static_cast<std::uint32_t>(a.type));
    std::vector<float> values(a.count * n);
    std::memcpy(values.data(), model.buffers[v.buffer].data.data() + v.byteOffset + a.byteOffset, values.size() * sizeof(float));
    return std::make_pair(n, values);
  };
  const auto [three, positions] = floats("POSITION");
  const std::vector<Vec3> corners = {{0, 0, 0}, {1, 0, 0}, {1, 0, -1}, {0, 0, -1}};
  int checked = 0;
  for (std::size_t v = 0; v < positions.size() / 3; ++v) {
    int corner = -1;
    for (int c = 0; c < 4; ++c)
      if (length(Vec3{positions[v * 3], positions[v * 3 + 1], positions[v * 3 + 2]} - corners[c]) < 1e-6) corner = c;
    ASSERT_GE(corner, 0);
    for (const auto& [name, expected] : {std::pair{"TANGENT", &tangent}, std::pair{"COLOR_0", &colour}, std::pair{"TEXCOORD_2", &uv2},
                                         std::pair{"_WEIGHT", &weight}}) {
      const auto [n, got] = floats(name);
      for (int k = 0; k < n; ++k) EXPECT_EQ(got[v * n + k], (*expected)[corner * n + k]) << name << " vertex " << v;
    }
    ++checked;
  }
  EXPECT_GE(checked, 4);
}

// A floor, a lamp and a skinned, morphing limb: two joints, one animated; a morph target with
// weights on the mesh and the node; a camera; an animation channel for a node outside the scene
// and a camera that is not one (both left out with a warning).
struct RiggedScene {
  std::vector<Vec3> limb = {{0, 0.1, 0}, {0.2, 0.1, 0}, {0.2, 0.1, -1}, {0, 0.1, -1}};
  std::vector<std::uint16_t> joints = {0, 0, 0, 0, 0, 1, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0};
  std::vector<float> weights = {1, 0, 0, 0, 0.5f, 0.5f, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0};
  std::vector<float> displacement = {0, 0.1f, 0, 0, 0.2f, 0, 0, 0.3f, 0, 0, 0.4f, 0};
  std::vector<float> inverse_bind = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1,
                                     1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0.5f, 1};
  std::vector<float> times = {0, 1, 2};
  std::vector<float> rotations = {0, 0, 0, 1, 0, 0.3826834f, 0, 0.9238795f, 0, 0, 0, 1};
  std::vector<float> morph_weights = {0, 1, 0};

  std::vector<std::uint8_t> glb() const {
    SceneBuilder b;
    b.add_quad({-1, 0, 1}, {2, 0, 0}, {0, 0, -2}, b.add_material({.name = "floor"}));  // node 0
    b.add_mesh(limb, {0, 1, 2, 0, 2, 3}, b.add_material({.name = "limb"}));            // node 1
    b.add_light({.type = "point", .intensity = 1, .position = {0, 1, 0}});               // node 2
    b.edit([this](tinygltf::Model& m) {
      tinygltf::Primitive& prim = m.meshes[1].primitives[0];
      prim.attributes["JOINTS_0"] = push_shorts(m, joints, TINYGLTF_TYPE_VEC4);
      prim.attributes["WEIGHTS_0"] = push_floats(m, weights, TINYGLTF_TYPE_VEC4);
      prim.targets.push_back({{"POSITION", push_floats(m, displacement, TINYGLTF_TYPE_VEC3, true)}});
      m.meshes[1].weights = {0.25};
      m.nodes[1].weights = {0.5};
      tinygltf::Node root, tip, eye, stray;
      root.name = "root joint", tip.name = "tip joint", eye.name = "eye", stray.name = "stray";
      tip.translation = {0, 0, -0.5};
      tip.rotation = {0, 0, 0, 1};
      eye.translation = {0, 1, 2};
      eye.camera = 0;
      for (tinygltf::Node* n : {&root, &tip, &eye, &stray}) m.nodes.push_back(*n);
      m.nodes[3].children = {4};  // root joint -> tip joint
      m.scenes[0].nodes.push_back(3);
      m.scenes[0].nodes.push_back(5);  // the eye; "stray" (6) is in no scene
      tinygltf::Skin skin;
      skin.name = "limb skin";
      skin.joints = {3, 4};
      skin.skeleton = 3;
      skin.inverseBindMatrices = push_floats(m, inverse_bind, TINYGLTF_TYPE_MAT4);
      m.skins.push_back(skin);
      m.nodes[1].skin = 0;
      tinygltf::Camera camera, broken;
      camera.name = "view", camera.type = "perspective";
      camera.perspective.yfov = 0.8, camera.perspective.znear = 0.05, camera.perspective.zfar = 100, camera.perspective.aspectRatio = 1.5;
      broken.name = "broken", broken.type = "perspective";  // zfar before znear
      broken.perspective.yfov = 0.5, broken.perspective.znear = 1, broken.perspective.zfar = 0.5;
      m.cameras = {camera, broken};
      tinygltf::Animation animation;
      animation.name = "wave";
      tinygltf::AnimationSampler turn, morph;
      turn.input = morph.input = push_floats(m, times, TINYGLTF_TYPE_SCALAR, true);
      turn.output = push_floats(m, rotations, TINYGLTF_TYPE_VEC4);
      morph.output = push_floats(m, morph_weights, TINYGLTF_TYPE_SCALAR);
      animation.samplers = {turn, morph};
      tinygltf::AnimationChannel bend, swell, lost;
      bend.sampler = 0, bend.target_node = 4, bend.target_path = "rotation";
      swell.sampler = 1, swell.target_node = 1, swell.target_path = "weights";
      lost.sampler = 0, lost.target_node = 6, lost.target_path = "rotation";
      animation.channels = {bend, swell, lost};
      m.animations.push_back(animation);
    });
    return b.glb();
  }
};

template <typename T>
std::vector<T> accessor_values(const tinygltf::Model& model, int index) {
  const tinygltf::Accessor& a = model.accessors[static_cast<std::size_t>(index)];
  const tinygltf::BufferView& v = model.bufferViews[static_cast<std::size_t>(a.bufferView)];
  std::vector<T> values(a.count * static_cast<std::size_t>(tinygltf::GetNumComponentsInType(static_cast<std::uint32_t>(a.type))));
  EXPECT_EQ(tinygltf::GetComponentSizeInBytes(static_cast<std::uint32_t>(a.componentType)), static_cast<int>(sizeof(T)));
  std::memcpy(values.data(), model.buffers[v.buffer].data.data() + v.byteOffset + a.byteOffset, values.size() * sizeof(T));
  return values;
}

// The bake takes the bind pose, the base shape and the rest transforms, and says so; scene.glb
// gives an engine the skin, the morph target, the animation and the camera back, with the
// joints, weights and displacements on the vertices they belonged to.
TEST(Outputs, SceneGlbKeepsSkinsMorphTargetsAnimationsAndCameras) {
  const RiggedScene rig;
  const Scene input = load_scene(rig.glb());
  const auto warned = [&](const std::string& a, const std::string& b) {
    return std::ranges::any_of(input.report.warnings, [&](const std::string& w) { return w.find(a) != std::string::npos && w.find(b) != std::string::npos; });
  };
  EXPECT_TRUE(warned("skins: 1 skin(s) not applied", "bind pose"));
  EXPECT_TRUE(warned("animations[0].channels[2].target.node: node 6 is not in the default scene", "scene.glb leaves it out"));
  EXPECT_TRUE(warned("cameras[1].perspective", "scene.glb leaves it out"));
  // Baked as stored: the limb lies where its POSITIONs say, undisplaced.
  for (const Triangle& t : input.triangles)
    if (t.node == 1)
      for (const Vec3& p : t.position) EXPECT_NEAR(p.y, 0.1, 1e-6);
  const BakeResult r = bake(input, parse_settings({"lightmap.resolution=16", "solver.backend=reference", "solver.max_iterations=1"}));
  const std::vector<std::uint8_t> glb = written_scene_glb(r, "rigged");
  tinygltf::Model model;
  tinygltf::TinyGLTF reader;
  std::string err, warn;
  ASSERT_TRUE(reader.LoadBinaryFromMemory(&model, &err, &warn, glb.data(), static_cast<unsigned>(glb.size()))) << err;
  const auto node_named = [&](const std::string& name) {
    for (std::size_t i = 0; i < model.nodes.size(); ++i)
      if (model.nodes[i].name == name) return static_cast<int>(i);
    return -1;
  };
  // The skin, its joints by name, its inverse bind matrices.
  ASSERT_EQ(model.skins.size(), 1u);
  const tinygltf::Skin& skin = model.skins[0];
  ASSERT_EQ(skin.joints.size(), 2u);
  EXPECT_EQ(skin.joints[0], node_named("root joint"));
  EXPECT_EQ(skin.joints[1], node_named("tip joint"));
  EXPECT_EQ(skin.skeleton, node_named("root joint"));
  EXPECT_EQ(accessor_values<float>(model, skin.inverseBindMatrices), rig.inverse_bind);
  EXPECT_EQ(model.nodes[static_cast<std::size_t>(node_named("tip joint"))].translation, (std::vector<double>{0, 0, -0.5}));
  // The limb's node has the skin and its morph weights; the floor has neither.
  int limb_node = -1, floor_node = -1;
  for (std::size_t i = 0; i < model.nodes.size(); ++i)
    if (model.nodes[i].mesh >= 0) (model.meshes[static_cast<std::size_t>(model.nodes[i].mesh)].primitives[0].material == 1 ? limb_node : floor_node) = static_cast<int>(i);
  ASSERT_GE(limb_node, 0);
  ASSERT_GE(floor_node, 0);
  EXPECT_EQ(model.nodes[static_cast<std::size_t>(limb_node)].skin, 0);
  EXPECT_EQ(model.nodes[static_cast<std::size_t>(limb_node)].weights, (std::vector<double>{0.5}));
  EXPECT_EQ(model.nodes[static_cast<std::size_t>(floor_node)].skin, -1);
  const tinygltf::Mesh& limb_mesh = model.meshes[static_cast<std::size_t>(model.nodes[static_cast<std::size_t>(limb_node)].mesh)];
  EXPECT_EQ(limb_mesh.weights, (std::vector<double>{0.25}));
  const tinygltf::Primitive& prim = limb_mesh.primitives[0];
  EXPECT_FALSE(model.meshes[static_cast<std::size_t>(model.nodes[static_cast<std::size_t>(floor_node)].mesh)].primitives[0].attributes.contains("JOINTS_0"));
  ASSERT_EQ(prim.targets.size(), 1u);
  // Vertex by vertex (matched by position): joints, weights and displacement as the input had them.
  const std::vector<float> positions = accessor_values<float>(model, prim.attributes.at("POSITION"));
  const std::vector<std::uint16_t> joints = accessor_values<std::uint16_t>(model, prim.attributes.at("JOINTS_0"));
  const std::vector<float> weights = accessor_values<float>(model, prim.attributes.at("WEIGHTS_0"));
  const std::vector<float> displacement = accessor_values<float>(model, prim.targets[0].at("POSITION"));
  std::set<int> corners_seen;
  for (std::size_t v = 0; v < positions.size() / 3; ++v) {
    int corner = -1;
    for (int c = 0; c < 4; ++c)
      if (length(Vec3{positions[v * 3], positions[v * 3 + 1], positions[v * 3 + 2]} - rig.limb[static_cast<std::size_t>(c)]) < 1e-6) corner = c;
    ASSERT_GE(corner, 0) << "vertex " << v;
    corners_seen.insert(corner);
    for (int k = 0; k < 4; ++k) {
      EXPECT_EQ(joints[v * 4 + k], rig.joints[static_cast<std::size_t>(corner * 4 + k)]);
      EXPECT_EQ(weights[v * 4 + k], rig.weights[static_cast<std::size_t>(corner * 4 + k)]);
    }
    for (int k = 0; k < 3; ++k) EXPECT_EQ(displacement[v * 3 + k], rig.displacement[static_cast<std::size_t>(corner * 3 + k)]);
  }
  EXPECT_EQ(corners_seen.size(), 4u);
  // The animation: both channels that target drawn nodes, on the nodes they targeted, with their keys.
  ASSERT_EQ(model.animations.size(), 1u);
  const tinygltf::Animation& animation = model.animations[0];
  EXPECT_EQ(animation.name, "wave");
  ASSERT_EQ(animation.channels.size(), 2u);
  for (const tinygltf::AnimationChannel& channel : animation.channels) {
    const tinygltf::AnimationSampler& sampler = animation.samplers[static_cast<std::size_t>(channel.sampler)];
    EXPECT_EQ(accessor_values<float>(model, sampler.input), rig.times);
    if (channel.target_path == "rotation") {
      EXPECT_EQ(channel.target_node, node_named("tip joint"));
      EXPECT_EQ(accessor_values<float>(model, sampler.output), rig.rotations);
    } else {
      EXPECT_EQ(channel.target_path, "weights");
      EXPECT_EQ(channel.target_node, limb_node);
      EXPECT_EQ(accessor_values<float>(model, sampler.output), rig.morph_weights);
    }
  }
  // The camera on its node; the broken one is gone.
  ASSERT_EQ(model.cameras.size(), 1u);
  EXPECT_EQ(model.cameras[0].name, "view");
  EXPECT_EQ(model.cameras[0].perspective.yfov, 0.8);
  EXPECT_EQ(model.cameras[0].perspective.aspectRatio, 1.5);
  EXPECT_EQ(model.nodes[static_cast<std::size_t>(node_named("eye"))].camera, 0);
  EXPECT_EQ(node_named("stray"), -1);
}

// scene.glb passes the Khronos glTF Validator (web/test/validate_glb.mjs, npm gltf-validator)
// with no error and no warning: the Cornell box, and a scene made here with what exercises the
// writer (a base colour texture with KHR_texture_transform, a doubleSided and an emissive
// material, a generated atlas, a mesh with NORMALs drawn twice, once mirrored under a parent,
// TANGENT and COLOR_0 written back), and the rigged scene (a skin, a morph target, an animation,
// a camera). Its infos are expected: MOZ_lightmap is an
// extension the validator does not know, so it counts the lightmap and TEXCOORD_1 as unused.
TEST(Outputs, SceneGlbPassesTheKhronosValidator) {
#ifndef RADBAKE_NODE
  GTEST_SKIP() << "built without the web page (RADBAKE_WEB=OFF or no Node.js), so without web/node_modules/gltf-validator";
#else
  SceneBuilder b;
  MaterialSpec checker{.name = "checker"};
  checker.texture_width = 2;
  checker.texture_height = 2;
  checker.texture_srgb = {200, 30, 30, 30, 200, 30, 30, 30, 200, 250, 250, 250};
  const int textured = b.add_material(checker);
  b.add_quad({-1, 0, 1}, {2, 0, 0}, {0, 0, -2}, b.add_material({.name = "two-sided", .double_sided = true}));
  b.add_mesh({{0, 0.2, 0}, {0.5, 0.2, 0}, {0.5, 0.7, 0}, {0, 0.7, 0}}, {0, 1, 2, 0, 2, 3}, textured, {},
             {{0.1, 0.2}, {0.9, 0.2}, {0.9, 0.8}, {0.1, 0.8}});
  b.add_attribute("TANGENT", 4, {1, 0, 0, 1, 1, 0, 0, 1, 1, 0, 0, 1, 1, 0, 0, 1});
  b.add_attribute("COLOR_0", 4, {1, 0, 0, 1, 0, 1, 0, 1, 0, 0, 1, 1, 1, 1, 1, 1});
  b.add_quad({-0.2, 0.9, -0.2}, {0.4, 0, 0}, {0, 0, 0.4}, b.add_material({.name = "lamp", .emissive = {1, 1, 1}}));
  b.add_sphere({-0.5, 0.3, -0.3}, 0.2, 6, 12, b.add_material({.name = "ball"}));
  nlohmann::json j = nlohmann::json::parse(b.gltf_json());
  j["materials"][textured]["pbrMetallicRoughness"]["baseColorTexture"]["extensions"]["KHR_texture_transform"] = {
      {"offset", {0.25, 0.5}}, {"rotation", 0.3}, {"scale", {2, -1}}};
  // A second, mirrored instance of the sphere (node 3) and an empty node under a parent of their own.
  j["nodes"].push_back({{"name", "instance"}, {"mesh", j["nodes"][3]["mesh"]}, {"translation", {0.9, 0, 0}}, {"scale", {-1, 1, 1}}});
  j["nodes"].push_back(nlohmann::json::object());  // an empty leaf, as a skin's joints often are: tinygltf would write it as null
  j["nodes"].push_back({{"name", "parent"}, {"rotation", {0, 0.3826834, 0, 0.9238795}}, {"children", {j["nodes"].size() - 2, j["nodes"].size() - 1}}});
  j["scenes"][0]["nodes"].push_back(j["nodes"].size() - 1);
  const std::string text = j.dump();
  const std::vector<std::string> settings = {"lightmap.resolution=64", "solver.backend=reference", "solver.max_iterations=3"};
  const fs::path out = fs::temp_directory_path() / ("radbake-validator-" + std::to_string(::getpid()));
  write_outputs(bake(load_scene(std::vector<std::uint8_t>(text.begin(), text.end())), parse_settings(settings)), out / "made");
  write_outputs(bake(load_scene_file(cornell_box_path()), parse_settings(settings)), out / "cornell");
  write_outputs(bake(load_scene(RiggedScene().glb()), parse_settings(settings)), out / "rigged");
  const std::string command = std::string(RADBAKE_NODE) + " " + RADBAKE_SOURCE_DIR + "/web/test/validate_glb.mjs " +
                              (out / "made" / "scene.glb").string() + " " + (out / "cornell" / "scene.glb").string() + " " +
                              (out / "rigged" / "scene.glb").string() + " 2>&1";
  std::string output;
  FILE* pipe = ::popen(command.c_str(), "r");
  ASSERT_NE(pipe, nullptr);
  char buffer[4096];
  while (std::fgets(buffer, sizeof buffer, pipe)) output += buffer;
  const int status = ::pclose(pipe);
  fs::remove_all(out);
  std::printf("%s", output.c_str());
  EXPECT_EQ(status, 0) << output;
  for (const char* name : {"made/scene.glb: 0 errors, 0 warnings", "cornell/scene.glb: 0 errors, 0 warnings", "rigged/scene.glb: 0 errors, 0 warnings"})
    EXPECT_NE(output.find(name), std::string::npos) << name << " not in:\n" << output;
#endif
}

}  // namespace
}  // namespace radbake::test
