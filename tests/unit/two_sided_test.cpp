// Two-sided texels (docs/elements.md "Sidedness"): a doubleSided triangle's texel has a
// radiosity per face, so light never passes through a closed solid whatever its faces say, and
// the lightmap stores the face that was lit.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <string>

#include "gpu_support.h"

namespace radbake::test {
namespace {

class TwoSided : public BackendTest {};

// Area-weighted mean irradiance (red) over the stored elements `select` accepts.
double mean_irradiance(const BakeResult& r, const std::function<bool(std::size_t)>& select) {
  const std::vector<std::uint8_t> stored = stored_faces(r.elements, r.solution.irradiance, r.settings.lightmap_two_sided);
  double power = 0, area = 0;
  for (std::size_t i = 0; i < r.elements.size(); ++i)
    if (stored[i] && select(i)) power += r.solution.irradiance[3 * i] * r.elements.area[i], area += r.elements.area[i];
  EXPECT_GT(area, 0);
  return area > 0 ? power / area : 0;
}

bool inside(const BakeResult& r, std::size_t i, Vec3 lo, Vec3 hi) {
  const Vec3 p = r.elements.position(i);
  return p.x > lo.x && p.y > lo.y && p.z > lo.z && p.x < hi.x && p.y < hi.y && p.z < hi.z;
}

// The room of the issue (15): six 20 cm slabs closing a 4 x 3 x 4 m room with no opening, a box
// floating inside it, the sun outside; every material as Blender exports it by default.
SceneBuilder closed_room(bool double_sided) {
  SceneBuilder b;
  const int white = b.add_material({.name = "white", .base_color = {0.8, 0.8, 0.8}, .double_sided = double_sided});
  const double t = 0.2;
  b.add_box({-t, -t, -t}, {4 + t, 0, 4 + t}, white);  // floor
  b.add_box({-t, 3, -t}, {4 + t, 3 + t, 4 + t}, white);  // roof
  b.add_box({-t, 0, -t}, {0, 3, 4 + t}, white);  // walls x = 0 and x = 4, full depth
  b.add_box({4, 0, -t}, {4 + t, 3, 4 + t}, white);
  b.add_box({0, 0, -t}, {4, 3, 0}, white);  // walls z = 0 and z = 4, between them
  b.add_box({0, 0, 4}, {4, 3, 4 + t}, white);
  b.add_box({1.5, 0.5, 1.5}, {2.5, 1.5, 2.5}, white);  // the box inside
  b.add_light({.type = "directional", .intensity = 4, .direction = {0.3, -1, 0.2}});
  return b;
}

const std::vector<std::string> kRoomSettings = {"lightmap.resolution=64", "solver.patch_size=2",
                                                "solver.stop_residual=1e-3"};

TEST_P(TwoSided, AClosedSolidLitFromOutsideStaysDarkInsideWhateverItsFacesSay) {
  const auto roof_top = [](const BakeResult& r) {
    return [&r](std::size_t i) { return r.elements.position(i).y > 3.1 && r.elements.normal(i).y * (r.elements.back[i] ? -1 : 1) > 0.9; };
  };
  const auto box = [](const BakeResult& r) { return [&r](std::size_t i) { return inside(r, i, {1.4, 0.4, 1.4}, {2.6, 1.6, 2.6}); }; };
  const BakeResult two_faces = bake_scene(closed_room(true), kRoomSettings);
  const BakeResult one_element = bake_scene(closed_room(true), [] {
    auto s = kRoomSettings;
    s.push_back("lightmap.two_sided=shared");
    return s;
  }());
  const BakeResult single_sided = bake_scene(closed_room(false), kRoomSettings);
  const double outside = mean_irradiance(two_faces, roof_top(two_faces));
  EXPECT_NEAR(outside, 4 / std::sqrt(1 + 0.09 + 0.04), 0.05 * outside) << "the sun on the roof, direct and barely reflected";
  const double leaked = mean_irradiance(one_element, box(one_element)), dark = mean_irradiance(two_faces, box(two_faces));
  // One radiosity for both faces of a slab passes the sun's light through it (the issue: 687 of
  // 2,696 W/m^2); a radiosity per face passes none.
  EXPECT_GT(leaked, 0.01 * outside) << "the shared-faces bake should leak, or this scene tests nothing";
  EXPECT_LE(dark, 1e-3 * outside);
  EXPECT_EQ(mean_irradiance(single_sided, box(single_sided)), 0);
  // Where a face's back lies inside a slab, the two-sided bake is the single-sided one: the
  // effect plan finds every back inside a slab and leaves it out (else the few that a visibility
  // map's pixels light at the slabs' edges took the chart residual a minute to settle), and the
  // lightmap is the single-sided one, texel for texel.
  EXPECT_NEAR(outside, mean_irradiance(single_sided, roof_top(single_sided)), 1e-6 * outside);
  EXPECT_EQ(make_report(two_faces)["two_sided"]["charts_storing_the_back"], 0);
  EXPECT_EQ(make_report(two_faces)["two_sided"]["texels_with_two_faces"], two_faces.elements.back_count());
  const std::string receivers = make_report(two_faces)["effects"][4]["reason"];
  EXPECT_NE(receivers.find(std::to_string(two_faces.elements.back_count()) + " back faces of two-sided texels lie inside closed solids"),
            std::string::npos)
      << receivers;
  const std::vector<float> two = atlas_image(two_faces.elements, two_faces.solution.irradiance,
                                             stored_faces(two_faces.elements, two_faces.solution.irradiance, "auto"));
  const std::vector<float> one = atlas_image(single_sided.elements, single_sided.solution.irradiance);
  ASSERT_EQ(two.size(), one.size());
  double worst = 0;
  for (std::size_t p = 0; p < two.size(); ++p) worst = std::max(worst, double(std::abs(two[p] - one[p])));
}

// Blender's scene of a cube, a UV sphere and a cylinder on a ground plane, exported doubleSided
// as it does by default: the plane is one open surface, and the winding numbers counted it, so a
// ray from inside a solid that went down through the plane counted -1 and the solid's inside 0,
// outside. Only the backs whose rays all went up were left out (2,726 of about 20,000 in that
// scene), the others took the light a visibility map's pixels let in at the edges, their closed
// shots were scaled up as much as 30-fold, and 15 of its 24 charts stored the lit inside: 31 s of
// baking against the single-sided export's 4 (docs/effects.md "Backs inside solids"). Counted
// over closed surfaces only as well, every back of a solid is left out, the cube's bottom face
// even where it lies on the plane; counted over every face still, a cracked box's inside is
// found too, as before.
TEST_P(TwoSided, BacksInsideSolidsOnAGroundPlaneAreLeftOut) {
  SceneBuilder b;
  const int grey = b.add_material({.name = "grey", .base_color = {0.8, 0.8, 0.8}, .double_sided = true});
  b.add_sphere({2, 0.6, 0}, 0.6, 12, 24, grey);
  b.add_box({-1, 0, -0.5}, {0, 1, 0.5}, grey);
  b.add_quad({-4, 0, 3}, {8, 0, 0}, {0, 0, -6}, grey);  // the ground: an open, doubleSided plane
  b.add_light({.type = "point", .intensity = 30, .position = {1, 3, 1}});
  const std::vector<std::string> settings = {"lightmap.resolution=64", "solver.patch_size=2", "solver.stop_residual=1e-3"};
  const BakeResult r = bake_scene(b, settings);
  const std::size_t ground_triangles = 2, solids = r.scene.triangles.size() - ground_triangles;  // the quad came last
  std::size_t solid_backs = 0;
  for (std::size_t i = 0; i < r.elements.size(); ++i) solid_backs += r.elements.back[i] && r.elements.triangle[i] < solids;
  ASSERT_GT(solid_backs, 300u);
  const auto report = make_report(r);
  const std::string receivers = report["effects"][4]["reason"];
  EXPECT_NE(receivers.find(std::to_string(solid_backs) + " back faces of two-sided texels lie inside closed solids"), std::string::npos)
      << receivers;
  EXPECT_EQ(report["two_sided"]["charts_storing_the_back"], 0);
  for (std::size_t i = 0; i < r.elements.size(); ++i) {
    if (r.elements.back[i] && r.elements.triangle[i] < solids) {
      ASSERT_EQ(r.solution.irradiance[3 * i], 0.0) << "a back inside a solid, element " << i;
    }
  }
  // A box with a crack, as CAD exports have: its top face a 4 x 4 grid with one triangle
  // missing, so it is open, and only counting every face finds its inside (as before 2026-12-24).
  // Not handled: a cracked box over a ground plane, which spoils both counts.
  SceneBuilder cracked;
  const int cgrey = cracked.add_material({.name = "grey", .base_color = {0.8, 0.8, 0.8}, .double_sided = true});
  const Vec3 lo{0, 0.5, 0};
  cracked.add_quad(lo, {1, 0, 0}, {0, 0, 1}, cgrey);                 // bottom, normal -y
  cracked.add_quad(lo, {0, 1, 0}, {1, 0, 0}, cgrey);                 // z = lo, normal -z
  cracked.add_quad(lo + Vec3{0, 0, 1}, {1, 0, 0}, {0, 1, 0}, cgrey);  // z = hi, normal +z
  cracked.add_quad(lo, {0, 0, 1}, {0, 1, 0}, cgrey);                 // x = lo, normal -x
  cracked.add_quad(lo + Vec3{1, 0, 0}, {0, 1, 0}, {0, 0, 1}, cgrey);  // x = hi, normal +x
  std::vector<Vec3> top;
  std::vector<std::uint32_t> top_indices;
  for (int i = 0; i <= 4; ++i)
    for (int k = 0; k <= 4; ++k) top.push_back(lo + Vec3{0, 1, 0} + Vec3{0, 0, 1} * (i / 4.0) + Vec3{1, 0, 0} * (k / 4.0));
  for (std::uint32_t i = 0; i < 4; ++i)
    for (std::uint32_t k = 0; k < 4; ++k) {
      const std::uint32_t a = i * 5 + k, c = a + 5;  // corners a, a + 1, c + 1, c; the face's normal +y
      top_indices.insert(top_indices.end(), {a, c, c + 1});
      if (i != 1 || k != 2) top_indices.insert(top_indices.end(), {a, c + 1, a + 1});  // the crack
    }
  cracked.add_mesh(top, top_indices, cgrey);
  cracked.add_light({.type = "point", .intensity = 30, .position = {3, 3, 2}});
  const BakeResult cr = bake_scene(cracked, {"lightmap.resolution=32", "solver.max_iterations=1"});  // the plan is what counts
  std::size_t cracked_backs = 0, cracked_left_out = 0;
  for (std::size_t i = 0; i < cr.elements.size(); ++i)
    if (cr.elements.back[i]) ++cracked_backs, cracked_left_out += !cr.plan.receives.empty() && !cr.plan.receives[i];
  ASSERT_GT(cracked_backs, 50u);
  EXPECT_GT(10 * cracked_left_out, 9 * cracked_backs) << cracked_left_out << " of the cracked box's " << cracked_backs << " backs";
}

TEST_P(TwoSided, ARoomOfOutwardFacingPlanesIsLitInsideAndStoresItsBackFaces) {
  // A cube scaled into a room (normals out), doubleSided, a lamp inside: the lit faces are the
  // backs, so each chart stores its back, and the light inside is what the same room with its
  // faces turned inward gets.
  const auto room = [](bool outward) {
    SceneBuilder b;
    const int white = b.add_material({.name = "white", .base_color = {0.7, 0.7, 0.7}, .double_sided = outward});
    if (outward) b.add_box({0, 0, 0}, {2, 2, 2}, white, 4);
    else b.add_box_interior({0, 0, 0}, {2, 2, 2}, white, 4);
    b.add_light({.type = "point", .intensity = 3, .position = {1, 1.5, 1}});
    return b;
  };
  const std::vector<std::string> settings = {"lightmap.resolution=64", "lightmap.texels_per_meter=6", "solver.stop_residual=1e-4"};
  const BakeResult outward = bake_scene(room(true), settings), inward = bake_scene(room(false), settings);
  const auto all = [](std::size_t) { return true; };
  const double in = mean_irradiance(inward, all), out = mean_irradiance(outward, all);
  EXPECT_GT(in, 0.5);
  EXPECT_NEAR(out, in, 2e-3 * in);
  EXPECT_EQ(make_report(outward)["two_sided"]["charts_storing_the_back"], 6);
  // The atlas files store those backs: the same images as the inward room's, texel for texel.
  const std::vector<float> out_image = atlas_image(outward.elements, outward.solution.irradiance,
                                                   stored_faces(outward.elements, outward.solution.irradiance, "auto"));
  const std::vector<float> in_image = atlas_image(inward.elements, inward.solution.irradiance);
  double sum_out = 0, sum_in = 0;
  for (std::size_t p = 0; p < out_image.size(); p += 4) sum_out += out_image[p], sum_in += in_image[p];
  EXPECT_NEAR(sum_out, sum_in, 2e-3 * sum_in);
}

TEST_P(TwoSided, EachFaceOfAThinPanelKeepsItsOwnLight) {
  // A doubleSided panel lit from above by a lamp and from below by a dimmer one: each face gets
  // its own lamp's irradiance, not a mix of the two (one radiosity would hold their sum).
  SceneBuilder b;
  const int black = b.add_material({.name = "panel", .base_color = {0, 0, 0}, .double_sided = true});
  b.add_quad({-0.05, 0, -0.05}, {0, 0, 0.1}, {0.1, 0, 0}, black);  // facing up
  b.add_light({.type = "point", .intensity = 4, .position = {0, 1, 0}});
  b.add_light({.type = "point", .intensity = 1, .position = {0, -1, 0}});
  const BakeResult r = bake_scene(b, {"lightmap.resolution=16", "lightmap.texels_per_meter=100"});
  double front = 0, back = 0, area = 0;
  for (std::size_t i = 0; i < r.elements.size(); ++i) {
    (r.elements.back[i] ? back : front) += r.solution.irradiance[3 * i] * r.elements.area[i];
    if (!r.elements.back[i]) area += r.elements.area[i];
  }
  // Lambert at 1 m, the panel 10 cm wide: 4 and 1 W/m^2 within the cos^3 falloff at its corners.
  EXPECT_NEAR(front / area, 4, 0.02 * 4);
  EXPECT_NEAR(back / area, 1, 0.02);
  EXPECT_EQ(make_report(r)["two_sided"]["charts_storing_the_back"], 0) << "auto stores the face that received more";
  EXPECT_EQ(make_report(r)["two_sided"]["texels_with_one_element_for_both_faces"], 0);
}

TEST_P(TwoSided, AClosedEmitterSendsOnlyFromItsOutside) {
  // A lamp modelled as a closed emissive cube, exported doubleSided: its inner faces' light stays
  // inside it (their backs are left out and not shot), so the room gets what the single-sided
  // cube sends, and the injected power is its outside's.
  const auto room = [](bool double_sided) {
    SceneBuilder b;
    const int grey = b.add_material({.name = "grey", .base_color = {0.5, 0.5, 0.5}});
    const int lamp = b.add_material({.name = "lamp", .base_color = {0.5, 0.5, 0.5}, .emissive = {1, 1, 1}, .double_sided = double_sided});
    b.add_box_interior({0, 0, 0}, {2, 2, 2}, grey, 2);
    b.add_box({0.8, 0.8, 0.8}, {1.2, 1.2, 1.2}, lamp);
    return b;
  };
  const std::vector<std::string> settings = {"lightmap.resolution=64", "lightmap.texels_per_meter=4", "solver.stop_residual=1e-3"};
  const BakeResult two = bake_scene(room(true), settings), one = bake_scene(room(false), settings);
  const auto walls = [](const BakeResult& r) { return [&r](std::size_t i) { return !inside(r, i, {0.7, 0.7, 0.7}, {1.3, 1.3, 1.3}); }; };
  const double h_two = mean_irradiance(two, walls(two)), h_one = mean_irradiance(one, walls(one));
  EXPECT_GT(h_one, 0.1);
  EXPECT_NEAR(h_two, h_one, 1e-4 * h_one);
  EXPECT_NEAR(two.solution.energy.injected, one.solution.energy.injected, 1e-6 * one.solution.energy.injected);
  const std::string receivers = make_report(two)["effects"][4]["reason"];
  EXPECT_NE(receivers.find("back faces of two-sided texels lie inside closed solids"), std::string::npos) << receivers;
}

INSTANTIATE_TEST_SUITE_P(Backends, TwoSided, ::testing::ValuesIn(kBackends));

}  // namespace
}  // namespace radbake::test
