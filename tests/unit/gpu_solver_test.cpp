// The vulkan backend against the CPU reference and against what must hold for any solver.
// Runs on the default device (lavapipe in CI) with the validation layer on.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>

#include <unistd.h>

#include "atomic_file.h"
#include "gpu_solver.h"
#include "gpu_support.h"
#include "image_io.h"

namespace radbake::test {
namespace {

class GpuSolverTest : public ValidatedTest<int> {};

struct Difference {
  double relative_rms = 0, worst_relative = 0;
};

// Relative RMS of b against a over every channel of every texel, and the worst texel relative
// to max(a, 10% of the mean), so dark texels do not dominate.
Difference compare(const BakeResult& a, const BakeResult& b) {
  Difference d;
  double sum_sq = 0, sum_ref = 0, mean = 0;
  for (double v : a.solution.irradiance) mean += v;
  mean /= static_cast<double>(a.solution.irradiance.size());
  for (std::size_t i = 0; i < a.solution.irradiance.size(); ++i) {
    const double diff = b.solution.irradiance[i] - a.solution.irradiance[i];
    sum_sq += diff * diff;
    sum_ref += a.solution.irradiance[i] * a.solution.irradiance[i];
    d.worst_relative = std::max(d.worst_relative, std::abs(diff) / std::max(a.solution.irradiance[i], 0.1 * mean));
  }
  d.relative_rms = std::sqrt(sum_sq / sum_ref);
  return d;
}

// On failure: the two irradiance atlases and their absolute difference, for a person to look at.
void write_difference_images(const std::string& name, const BakeResult& a, const BakeResult& b) {
  const std::filesystem::path dir = std::filesystem::path(RADBAKE_ARTIFACT_DIR);
  std::filesystem::create_directories(dir);
  std::vector<double> diff(a.solution.irradiance.size());
  for (std::size_t i = 0; i < diff.size(); ++i) diff[i] = std::abs(b.solution.irradiance[i] - a.solution.irradiance[i]);
  const auto write = [&](const std::string& file, const std::vector<double>& values) {
    const std::vector<float> pixels = atlas_image(a.elements, values);
    const int res = a.elements.atlas_resolution;
    write_file_atomically(dir / file, image::encode_exr(res, res, pixels.data()));
  };
  write(name + "_reference.exr", a.solution.irradiance);
  write(name + "_vulkan.exr", b.solution.irradiance);
  write(name + "_difference.exr", diff);
  ADD_FAILURE() << "difference images written to " << dir.string() << "/" << name << "_*.exr";
}

TEST_F(GpuSolverTest, CornellBoxMatchesTheReference) {
  const Scene scene = load_scene_file(cornell_box_path());
  // Texel shooters on both, the method itself; patch shooting trades accuracy for time (docs/performance.md).
  const std::vector<std::string> common = {"lightmap.resolution=64", "solver.stop_residual=5e-3", "solver.patch_size=1"};
  const auto settings_for = [&](const std::string& backend) {
    auto s = common;
    s.push_back("solver.backend=" + backend);
    return parse_settings(s);
  };
  const BakeResult reference = bake(scene, settings_for("reference"));
  const BakeResult vulkan = bake(scene, settings_for("vulkan"), {}, &validated_context());
  ASSERT_EQ(vulkan.solution.stop_reason, StopReason::converged);
  const Difference d = compare(reference, vulkan);
  const double absorbed = vulkan.solution.energy.absorbed / reference.solution.energy.absorbed - 1;
  RecordProperty("relative_rms", std::to_string(d.relative_rms));
  RecordProperty("absorbed_difference", std::to_string(absorbed));
  EXPECT_LE(d.relative_rms, 0.02);
  EXPECT_LE(std::abs(absorbed), 0.005);
  if (HasFailure()) write_difference_images("cornell", reference, vulkan);
}

TEST_F(GpuSolverTest, FlatFloorCutIntoManyTrianglesShowsNoSeams) {
  // 512 floor triangles under an emitting square and a point light: every texel gets what the
  // reference's exact rays give it, so no triangle edge shows as a dark line.
  SceneBuilder b;
  const int black = b.add_material({.name = "black", .base_color = {0, 0, 0}});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}});
  b.add_quad({-1, 0, -1}, {0, 0, 2}, {2, 0, 0}, black, 16);
  b.add_quad({-0.2, 0.6, -0.2}, {0.4, 0, 0}, {0, 0, 0.4}, lamp);
  b.add_light({.type = "point", .intensity = 0.3, .position = {0.5, 0.4, 0.3}});
  const std::vector<std::string> settings = {"lightmap.resolution=128", "lightmap.texels_per_meter=30", "solver.stop_residual=1e-4"};
  const BakeResult reference = bake_on("reference", b, settings);
  const BakeResult vulkan = bake_on("vulkan", b, settings);
  int floor_texels = 0;
  for (std::size_t i = 0; i < reference.elements.size(); ++i) {
    if (reference.elements.normal_y[i] < 0.99) continue;
    ++floor_texels;
    const double expected = reference.solution.irradiance[3 * i], got = vulkan.solution.irradiance[3 * i];
    ASSERT_GT(expected, 0);
    EXPECT_NEAR(got / expected, 1, 2e-3) << "floor texel " << reference.elements.texel[i] << " at " << reference.elements.position_x[i]
                                         << ", " << reference.elements.position_z[i];
  }
  EXPECT_GT(floor_texels, 3000);
}

// A convex faceted sphere (48 x 24 facets, a tool's smooth-shaded export) under a point light:
// nothing on it can shadow or light anything else on it, so every texel facing the lamp gets
// Lambert's law exactly, I cos / r^2 at its element's point, on both backends. Before 2026-12-22
// two things broke this on every curved mesh: a texel across a facet edge had its point at the
// centroid of its two pieces, inside the sphere, where the reference's rays are all blocked
// (black lines along the folds); and a GPU receiver whose map pixel showed the next facet was
// hidden by that facet's plane, which over a convex fold crosses every ray to it (black bands
// along every facet edge, 58% of the texels more than 1 W/m^2 off).
TEST_F(GpuSolverTest, AFacetedSphereGetsLambertsLawOnEveryFacet) {
  SceneBuilder b;
  b.add_sphere({0, 0.9, 0}, 0.6, 24, 48, b.add_material({}));
  const Vec3 lamp{1.2, 2.6, 0.8};
  const double intensity = 20;
  b.add_light({.type = "point", .intensity = intensity, .position = lamp});
  // The lamp's shot is all there is: the sphere cannot see itself, so its own shots reach nothing.
  const std::vector<std::string> settings = {"lightmap.resolution=192", "lightmap.chart_angle_deg=20", "solver.max_iterations=1"};
  for (const std::string backend : {"reference", "vulkan"}) {
    const BakeResult r = bake_on(backend, b, settings);
    int checked = 0, wrong = 0;
    double worst = 0;
    for (std::size_t i = 0; i < r.elements.size(); ++i) {
      const Vec3 to_lamp = lamp - r.elements.position(i);
      const double distance = length(to_lamp), cosine = dot(r.elements.normal(i), to_lamp) / distance;
      if (cosine < 0.1) continue;  // the terminator: which pixel a grazing texel falls in is quantised
      const double expected = intensity * cosine / (distance * distance), got = r.solution.irradiance[3 * i];
      ++checked;
      worst = std::max(worst, std::abs(got / expected - 1));
      if (std::abs(got / expected - 1) > 2e-3) ++wrong;
    }
    std::printf("%s: %d lit texels, %d off by more than 0.2%%, worst %.4f\n", backend.c_str(), checked, wrong, worst);
    EXPECT_GT(checked, 3000) << backend;
    EXPECT_EQ(wrong, 0) << backend;
  }
}

// A patch on a convex surface shoots from outside it. Its members' weighted centre lies inside
// the solid, below the surface by the patch's sag (here about 1.4 cm: patches of 4 x 4 texels of
// 6.6 cm on a 0.6 m sphere), and an eye there saw only the solid's inner faces: the light the
// sphere reflected never left it (a doubleSided sphere's backs took it instead, and glowed). So
// the floor round a sphere baked with patches lacked the sphere's bounce that texel shooters,
// each on the surface, deliver.
TEST_F(GpuSolverTest, ConvexPatchesShootFromOutsideTheirSolid) {
  SceneBuilder b;
  b.add_sphere({0, 0.6, 0}, 0.6, 24, 48, b.add_material({.name = "white", .base_color = {0.9, 0.9, 0.9}}));
  b.add_quad({-3, 0, 3}, {6, 0, 0}, {0, 0, -6}, b.add_material({.name = "floor", .base_color = {0.5, 0.5, 0.5}}));
  b.add_light({.type = "point", .intensity = 20, .position = {1.5, 1.2, 0}});
  const auto floor_near = [](const BakeResult& r) {
    double power = 0, area = 0;
    for (std::size_t i = 0; i < r.elements.size(); ++i) {
      const Vec3 p = r.elements.position(i);
      if (p.y > 1e-3 || std::hypot(p.x, p.z) > 1.2) continue;
      power += r.solution.irradiance[3 * i] * r.elements.area[i], area += r.elements.area[i];
    }
    return power / area;
  };
  const std::vector<std::string> common = {"lightmap.resolution=96", "solver.stop_residual=0", "solver.stop_chart_residual=0.02"};
  const auto with = [&](std::string patch) {
    auto s = common;
    s.push_back("solver.patch_size=" + patch);
    return bake_on("vulkan", b, s);
  };
  const BakeResult patches = with("4"), texels = with("1"), direct = bake_on("vulkan", b, {"lightmap.resolution=96", "effects.interreflection=off"});
  const double by_patches = floor_near(patches), by_texels = floor_near(texels), bounce = by_texels - floor_near(direct);
  std::printf("floor near the sphere: %.4f W/m^2 with patches, %.4f with texel shooters, of which bounced %.4f\n", by_patches, by_texels, bounce);
  ASSERT_GT(bounce, 0.1 * by_texels) << "the sphere's bounce should be a good part of the floor's light here";
  EXPECT_NEAR(by_patches, by_texels, 0.1 * bounce);
}

// Direct light on a floor (normal +y at height 0) against the reference backend's exact rays:
// the floor's texels, how many of a bake's are off by more than 2% of the floor's mean, and its
// mean over the reference's.
struct FloorAgainstReference {
  std::vector<std::size_t> floor;
  double floor_mean = 0;
  const BakeResult* reference = nullptr;

  explicit FloorAgainstReference(const BakeResult& r) : reference(&r) {
    for (std::size_t i = 0; i < r.elements.size(); ++i)
      if (r.elements.normal_y[i] > 0.99 && r.elements.position(i).y < 0.01) {
        floor.push_back(i);
        floor_mean += r.solution.irradiance[3 * i];
      }
    floor_mean /= static_cast<double>(std::max<std::size_t>(floor.size(), 1));
  }
  int wrong(const BakeResult& r) const {
    int count = 0;
    for (std::size_t i : floor) count += std::abs(r.solution.irradiance[3 * i] - reference->solution.irradiance[3 * i]) > 0.02 * floor_mean;
    return count;
  }
  double relative_rms(const BakeResult& r) const {
    double squares = 0, reference_squares = 0;
    for (std::size_t i : floor) {
      const double ref = reference->solution.irradiance[3 * i], diff = r.solution.irradiance[3 * i] - ref;
      squares += diff * diff, reference_squares += ref * ref;
    }
    return std::sqrt(squares / reference_squares);
  }
  double mean_ratio(const BakeResult& r) const {
    double mean = 0;
    for (std::size_t i : floor) mean += r.solution.irradiance[3 * i];
    return mean / static_cast<double>(floor.size()) / floor_mean;
  }
  int differing(const BakeResult& a, const BakeResult& b) const {
    int count = 0;
    for (std::size_t i : floor) count += a.solution.irradiance[3 * i] != b.solution.irradiance[3 * i];
    return count;
  }
};

TEST_F(GpuSolverTest, SmallPiecesRasterisedInComputeCastTheShadowsTheRaysDo) {
  // A point light over a sieve of 1,440 small squares over a floor cut into 18,432 triangles
  // (about 21k pieces, enough for the compute rasteriser, visibility_raster.comp.glsl): from the
  // light the squares span a few pixels each, so their shadows come from that pass with
  // gpu.small_piece_pixels=16 and from the draw stages with 0. Direct light only, so every floor
  // texel has a closed form the reference's exact rays give: the rasteriser's pixels may decide
  // a texel on a shadow's edge otherwise than the draw stages', but no more often.
  SceneBuilder b;
  const int grey = b.add_material({.name = "grey", .base_color = {0.5, 0.5, 0.5}});
  b.add_quad({-1, 0, -1}, {0, 0, 2}, {2, 0, 0}, grey, 96);
  constexpr int kCells = 60;
  const double cell = 1.2 / kCells;
  for (int i = 0; i < kCells; ++i)
    for (int k = 0; k < kCells; ++k)
      if ((i + k) % 2 == 0 && (i * 7 + k * 3) % 5 != 0)
        b.add_quad({-0.6 + i * cell, 0.3, -0.6 + k * cell}, {0, 0, 0.8 * cell}, {0.8 * cell, 0, 0}, grey);
  b.add_light({.type = "point", .intensity = 2.0, .position = {0.05, 0.9, -0.03}});
  // gpu.light_shadows=pixels: the pixel's triangle decides, so the map's pixels show in the answer
  // (with rays the receivers' own rays decide, and both paths give the same; the test below).
  const std::vector<std::string> common = {"lightmap.resolution=512", "lightmap.texels_per_meter=80", "effects.interreflection=off",
                                           "gpu.light_shadows=pixels"};
  auto with = [&](const std::string& extra) {
    auto s = common;
    s.push_back(extra);
    return s;
  };
  const BakeResult reference = bake_on("reference", b, common);
  const BakeResult drawn = bake_on("vulkan", b, with("gpu.small_piece_pixels=0"));
  const BakeResult rasterised = bake_on("vulkan", b, with("gpu.small_piece_pixels=16"));
  const FloorAgainstReference floor(reference);
  ASSERT_GT(floor.floor.size(), 20000u);
  const int drawn_wrong = floor.wrong(drawn), rasterised_wrong = floor.wrong(rasterised);
  RecordProperty("drawn_mismatches", drawn_wrong);
  RecordProperty("rasterised_mismatches", rasterised_wrong);
  EXPECT_GT(floor.differing(rasterised, drawn), 0) << "the two paths gave the same map to the bit: was the rasteriser used?";
  EXPECT_LT(drawn_wrong, static_cast<int>(floor.floor.size() / 4));  // texels within a pixel of a shadow's edge
  EXPECT_LE(rasterised_wrong, drawn_wrong * 5 / 4 + 10) << "of " << floor.floor.size() << " floor texels";
  EXPECT_NEAR(floor.mean_ratio(rasterised), 1, 0.01);
  EXPECT_NEAR(floor.mean_ratio(drawn), 1, 0.01);
}

TEST_F(GpuSolverTest, CutPiecesCastByTheirRaysShadowAsTheReferencesRaysDo) {
  // A point light 12 cm over a floor, among upright plates a few centimetres away: from the light
  // the plates and the floor around it subtend tens of degrees, so their pieces are the cut ones.
  // gpu.cut_pieces=cast finds their pixels by the pixels' rays (visibility_cast.comp.glsl),
  // tessellate through the tessellation stages' segments. Direct light only, against the
  // reference's exact rays: casting decides shadow-edge texels at least as well, and the floor's
  // light is the same on the whole.
  SceneBuilder b;
  const int grey = b.add_material({.name = "grey", .base_color = {0.5, 0.5, 0.5}});
  b.add_quad({-0.4, 0, -0.4}, {0, 0, 0.8}, {0.8, 0, 0}, grey, 16);
  for (int k = 0; k < 6; ++k) {
    const double angle = k * kPi / 3 + 0.2, r = 0.06 + 0.02 * k;
    const Vec3 at{r * std::cos(angle), 0, r * std::sin(angle)}, along{-0.04 * std::sin(angle), 0, 0.04 * std::cos(angle)};
    b.add_quad(at - along, along * 2.0, {0, 0.05 + 0.01 * k, 0}, grey);  // one face towards the light, the other away
    b.add_quad(at + along, along * -2.0, {0, 0.05 + 0.01 * k, 0}, grey);
  }
  b.add_light({.type = "point", .intensity = 0.5, .position = {0.01, 0.12, -0.02}});
  // The pixels decide (gpu.light_shadows=pixels), as in the test above.
  const std::vector<std::string> common = {"lightmap.resolution=384", "lightmap.texels_per_meter=240", "effects.interreflection=off",
                                           "gpu.light_shadows=pixels"};
  auto with = [&](const std::string& extra) {
    auto s = common;
    s.push_back(extra);
    return s;
  };
  const BakeResult reference = bake_on("reference", b, common);
  const BakeResult tessellated = bake_on("vulkan", b, with("gpu.cut_pieces=tessellate"));
  const BakeResult cast = bake_on("vulkan", b, with("gpu.cut_pieces=cast"));
  const FloorAgainstReference floor(reference);
  ASSERT_GT(floor.floor.size(), 20000u);
  const int tessellated_wrong = floor.wrong(tessellated), cast_wrong = floor.wrong(cast);
  const int differ = floor.differing(cast, tessellated);
  RecordProperty("tessellated_mismatches", tessellated_wrong);
  RecordProperty("cast_mismatches", cast_wrong);
  std::printf("floor texels %zu: wrong by 2%%: tessellated %d, cast %d; differing %d\n", floor.floor.size(), tessellated_wrong, cast_wrong,
              differ);
  EXPECT_GT(differ, 0) << "the two paths gave the same map to the bit: was the cast pass used?";
  EXPECT_LT(tessellated_wrong, static_cast<int>(floor.floor.size() / 10));
  EXPECT_LE(cast_wrong, tessellated_wrong * 5 / 4 + 10) << "of " << floor.floor.size() << " floor texels";
  EXPECT_NEAR(floor.mean_ratio(cast), 1, 0.01);
  EXPECT_NEAR(floor.mean_ratio(tessellated), 1, 0.01);
}

// A latitude-longitude sphere of `rings` x `segments` quads, every other triangle wound the other
// way (as meshes from some tools come): its welded edges join triangles whose normals disagree.
void add_sphere_of_mixed_windings(SceneBuilder& b, Vec3 centre, double radius, int rings, int segments, int material) {
  std::vector<Vec3> positions;
  for (int i = 0; i <= rings; ++i)
    for (int k = 0; k <= segments; ++k) {
      const double theta = kPi * i / rings, phi = 2 * kPi * k / segments;
      positions.push_back(centre + Vec3{std::sin(theta) * std::cos(phi), std::cos(theta), std::sin(theta) * std::sin(phi)} * radius);
    }
  std::vector<std::uint32_t> indices;
  const auto at = [&](int i, int k) { return static_cast<std::uint32_t>(i * (segments + 1) + k); };
  int count = 0;
  const auto add = [&](std::uint32_t a, std::uint32_t c, std::uint32_t d) {
    if (count++ % 2 == 0) indices.insert(indices.end(), {a, c, d});
    else indices.insert(indices.end(), {a, d, c});
  };
  for (int i = 0; i < rings; ++i)
    for (int k = 0; k < segments; ++k) {
      if (i > 0) add(at(i, k), at(i, k + 1), at(i + 1, k));
      if (i + 1 < rings) add(at(i, k + 1), at(i + 1, k + 1), at(i + 1, k));
    }
  b.add_mesh(positions, indices, material);
}

TEST_F(GpuSolverTest, LightsShadowWhereTheReceiversRaysAreBlocked) {
  // Two faceted spheres (one of mixed windings) and a block over a floor, under a point light
  // and the sun, direct light only, against the reference's exact rays. With
  // gpu.light_shadows=pixels the map pixel's triangle decides, so a shadow's edge lies wherever
  // the pixel centres put it, up to half a pixel out, and each texel it crosses is wholly lit or
  // dark by the pixel grid. With rays each
  // receiver's own ray is walked over the surfaces its pixel and the eight around it show
  // (receivers.comp.glsl visible_from_light): the edges are the rays' own, at any map side.
  SceneBuilder b;
  const int grey = b.add_material({.name = "grey", .base_color = {0.5, 0.5, 0.5}});
  b.add_quad({-2, 0, 2}, {4, 0, 0}, {0, 0, -4}, grey, 8);
  b.add_sphere({-0.5, 0.7, 0.2}, 0.4, 16, 32, grey);
  add_sphere_of_mixed_windings(b, {0.6, 0.5, 0.9}, 0.3, 12, 24, grey);  // the walk must count the flips, or it leaks
  const Vec3 lo{0.4, 0, -0.6}, d{0.5, 0.6, 0.4};
  b.add_quad(lo + Vec3{0, d.y, 0}, {0, 0, d.z}, {d.x, 0, 0}, grey);  // the block: top and four sides
  b.add_quad(lo, {0, d.y, 0}, {d.x, 0, 0}, grey);
  b.add_quad(lo + Vec3{0, 0, d.z}, {d.x, 0, 0}, {0, d.y, 0}, grey);
  b.add_quad(lo, {0, 0, d.z}, {0, d.y, 0}, grey);
  b.add_quad(lo + Vec3{d.x, 0, 0}, {0, d.y, 0}, {0, 0, d.z}, grey);
  b.add_light({.type = "point", .intensity = 20, .position = {0.1, 2.4, 0.3}});
  b.add_light({.type = "directional", .intensity = 2, .direction = normalize(Vec3{0.4, -1, 0.3})});
  const std::vector<std::string> common = {"lightmap.resolution=256", "effects.interreflection=off"};
  const auto with = [&](const std::string& shadows, const std::string& side) {
    auto s = common;
    s.push_back("gpu.light_shadows=" + shadows);
    s.push_back("gpu.visibility_resolution=" + side);
    return bake_on("vulkan", b, s);
  };
  const BakeResult reference = bake_on("reference", b, common);
  const FloorAgainstReference floor(reference);
  ASSERT_GT(floor.floor.size(), 10000u);
  const BakeResult pixels = with("pixels", "256"), rays = with("rays", "256"), rays_coarse = with("rays", "64");
  const int pixels_wrong = floor.wrong(pixels), rays_wrong = floor.wrong(rays), coarse_wrong = floor.wrong(rays_coarse);
  // The floor's: the mixed sphere's own sliver texels, where two triangles facing opposite ways
  // share a texel, differ from the reference alike with pixels and rays.
  const double pixels_off = floor.relative_rms(pixels), rays_off = floor.relative_rms(rays), coarse_off = floor.relative_rms(rays_coarse);
  std::printf("floor texels %zu off by 2%%: pixels %d, rays %d, rays at 64^2 maps %d; relative RMS %.4f, %.4f, %.4f\n", floor.floor.size(),
              pixels_wrong, rays_wrong, coarse_wrong, pixels_off, rays_off, coarse_off);
  RecordProperty("pixels_mismatches", pixels_wrong);
  RecordProperty("rays_mismatches", rays_wrong);
  ASSERT_GT(pixels_wrong, 100) << "the pixels should leave many shadow-edge texels wrong here, or the test shows nothing";
  EXPECT_LE(rays_wrong, pixels_wrong / 20);
  EXPECT_LE(coarse_wrong, pixels_wrong / 10);
  EXPECT_LT(rays_off, 0.2 * pixels_off);
  EXPECT_LT(rays_off, 0.005);
  EXPECT_LT(coarse_off, 0.25 * pixels_off) << "at maps a sixteenth the pixels";
  if (HasFailure()) write_difference_images("light_shadows", reference, rays);
}

TEST_F(GpuSolverTest, LampJustBelowTheCeilingShadowsIt) {
  // A lamp 0.1 mm under the ceiling, facing down, over a white floor: the ceiling right above the
  // lamp sees nothing of the floor, as the reference's rays say.
  SceneBuilder b;
  const int white = b.add_material({.name = "white", .base_color = {0.8, 0.8, 0.8}});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}});
  b.add_quad({0, 0, 0}, {0, 0, 1}, {1, 0, 0}, white);         // floor, facing up
  b.add_quad({0, 1, 0}, {1, 0, 0}, {0, 0, 1}, white);         // ceiling, facing down
  b.add_quad({0.3, 0.9999, 0.3}, {0.4, 0, 0}, {0, 0, 0.4}, lamp);  // lamp, facing down
  const std::vector<std::string> settings = {"lightmap.resolution=128", "lightmap.texels_per_meter=40", "solver.stop_residual=1e-3"};
  const BakeResult vulkan = bake_on("vulkan", b, settings);
  int hidden = 0;
  for (std::size_t i = 0; i < vulkan.elements.size(); ++i) {
    const Vec3 p = vulkan.elements.position(i);
    if (vulkan.elements.normal_y[i] > -0.99 || p.y < 0.99995) continue;  // the ceiling only
    if (std::abs(p.x - 0.5) < 0.17 && std::abs(p.z - 0.5) < 0.17) {
      EXPECT_EQ(vulkan.solution.irradiance[3 * i], 0) << "ceiling texel above the lamp at " << p.x << ", " << p.z;
      ++hidden;
    }
  }
  EXPECT_GT(hidden, 30);
}

TEST_F(GpuSolverTest, EnergyBalancesAtEveryBatch) {
  SceneBuilder b;
  const int red = b.add_material({.name = "red", .base_color = {0.63, 0.065, 0.05}});
  const int white = b.add_material({.name = "white", .base_color = {0.725, 0.71, 0.68}, .double_sided = true});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0.78, 0.78, 0.78}, .emissive = {1, 12.0 / 17, 4.0 / 17},
                                   .emissive_strength = 17});
  b.add_quad({0, 0, 0}, {0, 0, 1}, {1, 0, 0}, white);
  b.add_quad({1, 0, 0}, {0, 0, 1}, {0, 1, 0}, red);
  b.add_quad({0.4, 0.99, 0.4}, {0.2, 0, 0}, {0, 0, 0.2}, lamp);
  b.add_light({.type = "point", .intensity = 0.5, .position = {0.3, 0.5, 0.5}});
  b.add_light({.type = "directional", .intensity = 0.2, .direction = {0.3, -1, 0.2}});
  const Scene scene = b.load();
  const Settings settings = parse_settings({"lightmap.resolution=64", "lightmap.texels_per_meter=20", "solver.backend=vulkan"});
  const Atlas atlas = build_atlas(scene, settings);
  const Elements elements = build_elements(scene, atlas);
  GpuSolver solver(scene, elements, settings, &validated_context());
  solver.shoot_lights();
  for (int batch = 0; batch < 200 && solver.shoot_next_batch(); ++batch) {
    const EnergyBalance e = solver.energy();
    ASSERT_GT(e.emitted, 0);
    // Float on the GPU: each batch's delivered power is summed in float per workgroup.
    ASSERT_LT(std::abs(e.emitted - (e.absorbed + e.unshot + e.escaped)), 1e-5 * e.emitted) << "batch " << batch;
    ASSERT_GE(e.escaped, -1e-6 * e.emitted) << "energy created at batch " << batch;
  }
}

TEST_F(GpuSolverTest, BatchSizeChangesTheOrderNotTheAnswer) {
  SceneBuilder b;
  const int white = b.add_material({.name = "white", .base_color = {0.5, 0.5, 0.5}});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {4, 4, 4}});
  b.add_box_interior({0, 0, 0}, {1, 1, 1}, white);
  b.add_quad({0.1, 0.3, 0.1}, {0.3, 0, 0}, {0, 0, 0.3}, white);  // a floating shelf facing up
  b.add_quad({0.4, 0.99, 0.4}, {0.2, 0, 0}, {0, 0, 0.2}, lamp);
  const std::vector<std::string> common = {"lightmap.resolution=64", "lightmap.texels_per_meter=8", "solver.stop_residual=1e-4",
                                           "gpu.visibility_resolution=128"};
  auto one = common, many = common;
  one.push_back("gpu.batch=1");
  many.push_back("gpu.batch=32");
  const BakeResult a = bake_on("vulkan", b, one), c = bake_on("vulkan", b, many);
  EXPECT_LT(compare(a, c).relative_rms, 2e-3);
  EXPECT_LT(c.solution.last.iteration * 8, a.solution.last.iteration) << "batches of 32 should need far fewer iterations";
}

TEST(MapSideTest, TheCubeRootOfTheShotsShareWithinTheLimits) {
  EXPECT_EQ(map_side(10, 10, 256, 64), 256u) << "the largest shot gets the full map";
  EXPECT_EQ(map_side(20, 10, 256, 64), 256u) << "a shot above the reference too";
  EXPECT_EQ(map_side(10.0 / 8, 10, 256, 16), 128u) << "an eighth of the power, half the side";
  EXPECT_EQ(map_side(10.0 / 64, 10, 256, 16), 64u);
  EXPECT_EQ(map_side(10.0 / 7, 10, 256, 16), 136u) << "rounded up to a multiple of 8 (256 / 7^(1/3) = 133.9)";
  EXPECT_EQ(map_side(1e-9, 10, 256, 96), 96u) << "never below the least side";
  EXPECT_EQ(map_side(0, 10, 256, 96), 96u);
  EXPECT_EQ(map_side(1, 10, 128, 512), 128u) << "a least side above the full one leaves every map full";
  EXPECT_EQ(map_side(1, 0, 256, 64), 256u) << "no reference yet: full";
}

TEST_F(GpuSolverTest, DimShotsOnSmallerMapsKeepTheAnswer) {
  // Dim shots' maps shrink (gpu.visibility_min_resolution, map_side): the lamp's own shots keep
  // the full map, so its shadows stay sharp, and the indirect light moves by far less than the
  // bake's own error. An occluder hangs between the lamp and the floor, so visibility matters.
  SceneBuilder b;
  const int white = b.add_material({.name = "white", .base_color = {0.7, 0.7, 0.7}});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {4, 4, 4}});
  b.add_box_interior({0, 0, 0}, {1, 1, 1}, white);
  b.add_quad({0.3, 0.5, 0.3}, {0, 0, 0.4}, {0.4, 0, 0}, white);   // a shelf facing down, at half height
  b.add_quad({0.3, 0.5, 0.3}, {0.4, 0, 0}, {0, 0, 0.4}, white);   // and its top, facing up
  b.add_quad({0.4, 0.99, 0.4}, {0.2, 0, 0}, {0, 0, 0.2}, lamp);
  const std::vector<std::string> common = {"lightmap.resolution=64", "lightmap.texels_per_meter=16", "solver.stop_residual=3e-3",
                                           "solver.patch_size=2", "gpu.visibility_resolution=256"};
  auto shrinking = common;
  shrinking.push_back("gpu.visibility_min_resolution=128");
  const BakeResult a = bake_on("vulkan", b, common), c = bake_on("vulkan", b, shrinking);
  EXPECT_EQ(a.solution.map_sides.smallest, 256) << "by default every map is full";
  EXPECT_EQ(c.solution.map_sides.smallest, 128);
  EXPECT_LT(c.solution.map_sides.side_sum / double(c.solution.map_sides.maps), 0.8 * 256) << "most shots are dim";
  const Difference d = compare(a, c);
  // Measured 0.0024 on the atlas before 2026-12-23; since, 0.0060 (padding 1), 0.0022 (2) and
  // 0.0067 (3) on three layouts of the same room: the two bakes shoot in different orders, and
  // with 2 x 2 patches the order moves the answer within the patches' own error
  // (Scale.EmissionFromOneMillionthToAMillionIsLinear).
  EXPECT_LT(d.relative_rms, 0.01);
  EXPECT_NEAR(c.solution.energy.absorbed / a.solution.energy.absorbed, 1, 1.5e-3);  // measured 0.9994
  // Under the shelf only indirect light arrives: it is what the small maps decide.
  const auto under = [&](const BakeResult& r) {
    return received_power(r, [&](std::size_t i) {
      return r.elements.normal_y[i] > 0.99 && r.elements.position_y[i] < 0.01 && std::abs(r.elements.position_x[i] - 0.5) < 0.1 &&
             std::abs(r.elements.position_z[i] - 0.5) < 0.1;
    });
  };
  ASSERT_GT(under(a), 0);
  EXPECT_NEAR(under(c) / under(a), 1, 0.01);  // measured 0.9977
}

TEST_F(GpuSolverTest, FinerEmitterPatchesBringTheDirectLightBack) {
  // Coarse patches are most wrong where they shoot the direct light: the lamp's 8 x 8 patches
  // light the room as a few large squares. With solver.emitter_patch_size=1 the lamp shoots
  // texel by texel while the rest keeps its 8 x 8 patches, and the answer moves most of the way
  // to the texel-by-texel bake at the cost of the lamp's own texels.
  const Scene scene = load_scene_file(cornell_box_path());
  const std::vector<std::string> common = {"lightmap.resolution=48", "solver.stop_residual=1e-2"};
  const auto run = [&](std::vector<std::string> extra) {
    extra.insert(extra.end(), common.begin(), common.end());
    return bake(scene, parse_settings(extra), {}, &validated_context());
  };
  const BakeResult texels = run({"solver.patch_size=1"});
  const BakeResult coarse = run({"solver.patch_size=8"});
  const BakeResult fine_lamp = run({"solver.patch_size=8", "solver.emitter_patch_size=1"});
  const double coarse_error = compare(texels, coarse).relative_rms, fine_lamp_error = compare(texels, fine_lamp).relative_rms;
  RecordProperty("coarse_rms", std::to_string(coarse_error));
  RecordProperty("fine_lamp_rms", std::to_string(fine_lamp_error));
  EXPECT_LT(fine_lamp_error, 0.7 * coarse_error) << "coarse " << coarse_error << ", fine lamp " << fine_lamp_error;
  const auto absorbed_off = [&](const BakeResult& r) { return std::abs(r.solution.energy.absorbed / texels.solution.energy.absorbed - 1); };
  // Measured: RMS 0.085 -> 0.043 from the texel bake, absorbed power 1.5% -> 0.74% off, 185 -> 231 maps (3140 texel by texel).
  EXPECT_LT(absorbed_off(fine_lamp), absorbed_off(coarse));
  EXPECT_LT(fine_lamp.solution.map_sides.maps, texels.solution.map_sides.maps / 4) << "the rest still shoots as patches";
}

// The receivers and apply passes bind a batch's factors (elements x shooters) and maps (pixels x
// shooters) as texel buffers, whose views hold at most maxTexelBufferElements texels. On a device
// whose limit holds five shooters' factors, a bake asking for gpu.batch=32 runs batches of five:
// the same bake, bit for bit, as gpu.batch=5. Where the limit holds fewer than two it fails at
// set-up, naming the settings that make it so.
TEST_F(GpuSolverTest, BatchesShrinkToWhatATexelBufferHolds) {
  const Scene scene = load_scene_file(cornell_box_path());
  const auto settings = [](const std::string& batch) {
    return parse_settings({"quality=custom", "lightmap.resolution=32", "gpu.visibility_resolution=16", "solver.max_iterations=4",
                           "solver.stop_residual=0", "gpu.batch=" + batch});
  };
  const BakeResult five = bake(scene, settings("5"), {}, &validated_context());
  const std::uint32_t elements = static_cast<std::uint32_t>(five.elements.size());
  ASSERT_GT(elements, 16u * 16u) << "the factors, not the maps, must set the limit here";
  // Never destroyed, like the shared context (gpu_support.h).
  static gpu::Context* small = new gpu::Context(gpu::ContextOptions{.validation = true, .max_texel_buffer_elements = 5 * elements + 3});
  const BakeResult cut = bake(scene, settings("32"), {}, small);
  EXPECT_EQ(cut.solution.gpu_passes.batch_shooters, 5);
  EXPECT_EQ(five.solution.gpu_passes.batch_shooters, 5);
  EXPECT_EQ(cut.solution.last.shots, five.solution.last.shots);
  EXPECT_EQ(cut.solution.irradiance, five.solution.irradiance) << "batches of five on both";
  static gpu::Context* tiny = new gpu::Context(gpu::ContextOptions{.validation = true, .max_texel_buffer_elements = 2 * elements - 1});
  try {
    (void)bake(scene, settings("32"), {}, tiny);
    ADD_FAILURE() << "a device that cannot bind two shooters' factors baked";
  } catch (const SceneError& e) {
    EXPECT_NE(std::string(e.what()).find("lightmap.resolution"), std::string::npos) << e.what();
  }
  for (const gpu::Context* context : {small, tiny})
    for (const std::string& message : context->validation_messages()) ADD_FAILURE() << "Vulkan validation: " << message;
}

TEST_F(GpuSolverTest, TwoSidedShootersFitBatchesOfOne) {
  // A two-sided lamp needs a map per face; with gpu.batch=1 it must still be shot, both faces.
  SceneBuilder b;
  const int grey = b.add_material({.name = "grey", .base_color = {0.5, 0.5, 0.5}});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0.5, 0.5, 0.5}, .emissive = {1, 1, 1}, .double_sided = true});
  b.add_quad({0, 0, 0}, {0, 0, 1}, {1, 0, 0}, grey);                    // floor, facing up
  b.add_quad({0, 1, 0}, {1, 0, 0}, {0, 0, 1}, grey);                    // ceiling, facing down
  b.add_quad({0.3, 0.5, 0.3}, {0.4, 0, 0}, {0, 0, 0.4}, lamp);          // two-sided lamp between them
  const BakeResult r = bake_on("vulkan", b, {"lightmap.resolution=64", "lightmap.texels_per_meter=16", "gpu.batch=1",
                                             "solver.stop_residual=1e-3"});
  EXPECT_EQ(r.solution.stop_reason, StopReason::converged);
  EXPECT_LE(r.solution.last.residual, 1e-3);
  const double floor = received_power(r, [&](std::size_t i) { return r.elements.normal_y[i] > 0.99 && r.elements.position_y[i] < 0.01; });
  const double ceiling = received_power(r, [&](std::size_t i) { return r.elements.normal_y[i] < -0.99 && r.elements.position_y[i] > 0.99; });
  EXPECT_GT(floor, 0);
  EXPECT_NEAR(ceiling / floor, 1, 0.02);  // the setup is symmetric about y = 0.5
}

TEST_F(GpuSolverTest, DeviceMemoryGivesTheSameAnswerAsHostMemory) {
  // gpu.memory=device keeps the large buffers out of the host's reach: uploads, read-backs and
  // the selection's unshot edits all go through staging copies and fills (a discrete GPU's
  // path, run here on lavapipe under validation). The same passes on the same numbers: the
  // same answer to the bit, texel and patch shooters, lights of every kind, two-sided shooters.
  SceneBuilder b;
  const int white = b.add_material({.name = "white", .base_color = {0.6, 0.55, 0.5}});
  const int shelf = b.add_material({.name = "shelf", .base_color = {0.4, 0.5, 0.6}, .double_sided = true});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {4, 3, 2}});
  b.add_box_interior({0, 0, 0}, {1, 1, 1}, white);
  b.add_quad({0.1, 0.3, 0.1}, {0.5, 0, 0}, {0, 0, 0.4}, shelf);
  b.add_quad({0.4, 0.99, 0.4}, {0.2, 0, 0}, {0, 0, 0.2}, lamp);
  b.add_light({.type = "point", .intensity = 0.5, .position = {0.7, 0.6, 0.5}});
  b.add_light({.type = "spot", .intensity = 0.8, .position = {0.2, 0.8, 0.8}, .direction = normalize(Vec3{0.3, -1, 0})});
  for (const char* patch : {"solver.patch_size=1", "solver.patch_size=4"}) {
    const std::vector<std::string> common = {"lightmap.resolution=64", "lightmap.texels_per_meter=10", "solver.stop_residual=3e-2",
                                             "gpu.visibility_resolution=64", patch};
    auto host = common, device = common;
    host.push_back("gpu.memory=host");
    device.push_back("gpu.memory=device");
    const BakeResult a = bake_on("vulkan", b, host), c = bake_on("vulkan", b, device);
    ASSERT_EQ(a.solution.irradiance.size(), c.solution.irradiance.size());
    EXPECT_EQ(a.solution.last.iteration, c.solution.last.iteration) << patch;
    EXPECT_EQ(a.solution.last.shots, c.solution.last.shots) << patch;
    std::size_t differ = 0;
    for (std::size_t i = 0; i < a.solution.irradiance.size(); ++i) differ += a.solution.irradiance[i] != c.solution.irradiance[i];
    EXPECT_EQ(differ, 0u) << patch << ": irradiance values differ between host and device memory";
    for (std::size_t i = 0; i < a.solution.unshot.size(); ++i) ASSERT_EQ(a.solution.unshot[i], c.solution.unshot[i]) << patch << " " << i;
    EXPECT_GT(a.solution.last.shots, 20) << patch;
  }
}

TEST_F(GpuSolverTest, ASecondBakeOnTheContextMakesNoPipelinesAndGivesTheSameAnswer) {
  // The context keeps the layouts, pipelines and render pass its bakes make (Context::kept): a
  // later bake builds its passes from them and makes none, and its answer is the same to the
  // bit, since the same passes run on the same numbers.
  gpu::Context& context = validated_context();
  const Settings settings = parse_settings({"quality=custom", "solver.backend=vulkan", "lightmap.resolution=32", "solver.patch_size=4",
                                            "solver.max_iterations=3"});
  const BakeResult first = bake(load_scene_file(cornell_box_path()), settings, {}, &context);
  const std::size_t made = context.kept_made();
  EXPECT_GE(made, 15u);  // every pass's pipeline and layouts, the render pass
  const BakeResult second = bake(load_scene_file(cornell_box_path()), settings, {}, &context);
  EXPECT_EQ(context.kept_made(), made) << "the second bake made objects the first had made";
  ASSERT_EQ(first.solution.irradiance.size(), second.solution.irradiance.size());
  EXPECT_EQ(first.solution.last.shots, second.solution.last.shots);
  EXPECT_TRUE(first.solution.irradiance == second.solution.irradiance);
}

// RADBAKE_GPU_DUMP (docs/gpu.md): each pass's written buffers, copied as the pass left them. After
// one batch, the irradiance shot_apply wrote is the bake's answer.
TEST_F(GpuSolverTest, TheBufferDumpHoldsWhatEachPassWrote) {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / ("radbake_dump_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  ::setenv("RADBAKE_GPU_DUMP", dir.c_str(), 1);
  SceneBuilder b;
  const int grey = b.add_material({.name = "grey", .base_color = {0.5, 0.5, 0.5}});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}});
  b.add_quad({0, 0, 0}, {0, 0, 1}, {1, 0, 0}, grey);            // floor, facing up
  b.add_quad({0.3, 0.5, 0.3}, {0.4, 0, 0}, {0, 0, 0.4}, lamp);  // lamp above it, facing down
  const BakeResult r = bake_on("vulkan", b, {"lightmap.resolution=32", "lightmap.texels_per_meter=16", "solver.max_iterations=1"});
  ::unsetenv("RADBAKE_GPU_DUMP");
  ASSERT_TRUE(std::filesystem::exists(dir / "batch-0000" / "01-selection-SpanMax.bin")) << "the first submission only selects";
  std::map<std::string, std::uintmax_t> files;
  for (const auto& entry : std::filesystem::directory_iterator(dir / "batch-0001")) files[entry.path().filename().string()] = entry.file_size();
  for (const char* expected : {"01-visibility-VisibleMask.bin", "02-receivers-shot_factor.bin", "03-shot_scale-ShotScales.bin",
                               "04-shot_apply-irradiance.bin", "05-selection-SpanMax.bin"})
    EXPECT_TRUE(files.count(expected)) << expected << " missing";
  const std::size_t elements = r.solution.irradiance.size() / 3;
  ASSERT_EQ(files["04-shot_apply-irradiance.bin"], elements * 4 * sizeof(float));
  std::ifstream in(dir / "batch-0001" / "04-shot_apply-irradiance.bin", std::ios::binary);
  std::vector<float> h(elements * 4);
  in.read(reinterpret_cast<char*>(h.data()), static_cast<std::streamsize>(h.size() * sizeof(float)));
  double dumped = 0, baked = 0;
  for (std::size_t i = 0; i < elements; ++i) dumped += double(h[4 * i]) + h[4 * i + 1] + h[4 * i + 2];
  for (double v : r.solution.irradiance) baked += v;
  EXPECT_GT(baked, 0);
  EXPECT_NEAR(dumped / baked, 1, 1e-5);
  std::filesystem::remove_all(dir);
}

TEST_F(GpuSolverTest, UnknownDeviceFailsTheBakeWithItsName) {
  SceneBuilder b;
  b.add_quad({0, 0, 0}, {0, 0, 1}, {1, 0, 0}, b.add_material({.name = "lamp", .emissive = {1, 1, 1}}));
  try {
    bake_scene(b, {"solver.backend=vulkan", "gpu.device=no such gpu", "lightmap.resolution=16"});
    FAIL() << "expected an error";
  } catch (const gpu::VulkanError& e) {
    EXPECT_NE(std::string(e.what()).find("no such gpu"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace radbake::test
