// Scenes for the effect plan's rules (docs/effects.md): shared by tests/unit/effects_test.cpp
// and the benchmark tests/bench/effects.cpp.
#pragma once

#include "gltf_builder.h"

namespace radbake::test {

// A grey 1 m box seen from inside, with a point light at its centre: one convex, watertight
// enclosure.
inline SceneBuilder lit_box(Vec3 light_at = {0.5, 0.5, 0.5}, double rho = 0.5) {
  SceneBuilder b;
  const int grey = b.add_material({.name = "grey", .base_color = {rho, rho, rho}});
  b.add_box_interior({0, 0, 0}, {1, 1, 1}, grey, 2);
  b.add_light({.type = "point", .intensity = 2, .position = light_at});
  return b;
}

// The same box with a block standing on its floor: the block shadows.
inline SceneBuilder box_with_block(double rho = 0.5) {
  SceneBuilder b = lit_box({0.5, 0.9, 0.5}, rho);
  const int grey = b.add_material({.name = "block", .base_color = {rho, rho, rho}});
  const Vec3 lo{0.3, 0, 0.3}, d{0.3, 0.4, 0.3};
  b.add_quad(lo + Vec3{0, d.y, 0}, {0, 0, d.z}, {d.x, 0, 0}, grey);  // top
  b.add_quad(lo, {0, d.y, 0}, {d.x, 0, 0}, grey);
  b.add_quad(lo + Vec3{0, 0, d.z}, {d.x, 0, 0}, {0, d.y, 0}, grey);
  b.add_quad(lo, {0, 0, d.z}, {0, d.y, 0}, grey);
  b.add_quad(lo + Vec3{d.x, 0, 0}, {0, d.y, 0}, {0, 0, d.z}, grey);
  return b;
}

// A 4 m ground plane under the sun and a point light.
inline SceneBuilder ground_plane() {
  SceneBuilder b;
  const int grey = b.add_material({.name = "ground", .base_color = {0.6, 0.6, 0.6}});
  b.add_quad({-2, 0, -2}, {0, 0, 4}, {4, 0, 0}, grey, 2);
  b.add_light({.type = "directional", .intensity = 3, .direction = normalize(Vec3{0.3, -1, 0.2})});
  b.add_light({.type = "point", .intensity = 5, .position = {0.5, 1, 0}});
  return b;
}

// rho = 0 everywhere, a lamp under the ceiling, a point light and a floating occluder that
// shadows: only the emitters and the light have anything to shoot.
inline SceneBuilder black_box_with_lamp() {
  SceneBuilder b;
  const int black = b.add_material({.name = "black", .base_color = {0, 0, 0}});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}, .emissive_strength = 4});
  b.add_box_interior({0, 0, 0}, {1, 1, 1}, black, 1);
  b.add_quad({0.4, 0.99, 0.4}, {0.2, 0, 0}, {0, 0, 0.2}, lamp);
  b.add_quad({0.3, 0.4, 0.3}, {0, 0, 0.4}, {0.4, 0, 0}, black);  // a floating occluder, facing up
  b.add_light({.type = "point", .intensity = 1, .position = {0.2, 0.8, 0.7}});
  return b;
}

// The lit box with its +x wall red: one coloured surface keeps three channels.
inline SceneBuilder box_with_red_wall() {
  SceneBuilder b;
  const int grey = b.add_material({.name = "grey", .base_color = {0.5, 0.5, 0.5}});
  const int red = b.add_material({.name = "red", .base_color = {0.6, 0.1, 0.1}});
  const Vec3 ex{1, 0, 0}, ey{0, 1, 0}, ez{0, 0, 1};
  b.add_quad({0, 0, 0}, ez, ex, grey, 2);  // floor
  b.add_quad(ey, ex, ez, grey, 2);         // ceiling
  b.add_quad({0, 0, 0}, ex, ey, grey, 2);
  b.add_quad(ez, ey, ex, grey, 2);
  b.add_quad({0, 0, 0}, ey, ez, grey, 2);
  b.add_quad(ex, ez, ey, red, 2);  // x = 1, facing -x
  b.add_light({.type = "point", .intensity = 2, .position = {0.5, 0.5, 0.5}});
  return b;
}

// A box lit by a lamp panel just under its ceiling, facing down, with a shelf (a slab with a top
// and an underside) at mid height. In a direct-only bake the ceiling and the shelf's underside
// face away from the lamp, or lie behind it, and can receive nothing.
inline SceneBuilder lamp_room(double rho = 0.5) {
  SceneBuilder b;
  const int grey = b.add_material({.name = "grey", .base_color = {rho, rho, rho}});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}, .emissive_strength = 6});
  b.add_box_interior({0, 0, 0}, {1, 1, 1}, grey, 2);
  b.add_quad({0.35, 0.99, 0.35}, {0.3, 0, 0}, {0, 0, 0.3}, lamp);  // facing down
  b.add_quad({0.15, 0.45, 0.2}, {0.5, 0, 0}, {0, 0, 0.6}, grey);   // the shelf's underside, facing down
  b.add_quad({0.15, 0.5, 0.2}, {0, 0, 0.6}, {0.5, 0, 0}, grey);    // its top, facing up
  return b;
}

// A ground plane under two lamp panels: one faces the ground, the other the open sky above it,
// where its light reaches nothing.
inline SceneBuilder ground_with_sky_lamp() {
  SceneBuilder b;
  const int grey = b.add_material({.name = "ground", .base_color = {0.6, 0.6, 0.6}});
  const int lamp = b.add_material({.name = "lamp", .base_color = {0, 0, 0}, .emissive = {1, 1, 1}, .emissive_strength = 4});
  b.add_quad({-2, 0, -2}, {0, 0, 4}, {4, 0, 0}, grey, 2);
  b.add_quad({-1, 1, -0.5}, {1, 0, 0}, {0, 0, 1}, lamp);    // facing down, at the ground
  b.add_quad({0.2, 1.2, -0.5}, {0, 0, 1}, {1, 0, 0}, lamp);  // facing up, at the sky
  return b;
}

// A box seen from inside with nothing emitting.
inline SceneBuilder dark_box() {
  SceneBuilder b;
  b.add_box_interior({0, 0, 0}, {1, 1, 1}, b.add_material({}));
  return b;
}

}  // namespace radbake::test
