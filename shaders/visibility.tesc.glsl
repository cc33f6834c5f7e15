#version 450
// Visibility, tessellation control: how finely to cut each triangle for this shooter.
//
// The stereographic map bends straight edges into circle arcs, and the rasteriser draws chords:
// a piece spanning a radians as seen from the eye misplaces its edges by about a^2 / 8 radians.
// Each edge is cut into ceil(angle it subtends / max_edge_angle) equal segments. The count
// depends on the edge's two end points only, so two triangles sharing an edge cut it alike and
// no crack opens between them. Near the shooter (a wall meeting the floor under an element, a
// lamp 0.3 m from a wall) edges subtend up to pi and are cut finely; far away they stay whole.
// Equal segments of an edge passing close to the eye still subtend more than the rest (up to
// ~70 degrees for a texel 3 cm from a wall); where that matters, at the clipped rim, the
// receivers look up from inside it and the closed-map test leaves it out. Cutting by the edge's
// distance instead (L / (d max_edge_angle)) made every nearby edge 64 segments: 12 times the time.
// Only the pieces the sort pass (visibility_sort.comp.glsl) found needing a cut come here.
#extension GL_GOOGLE_include_directive : require
#include "gpu_shared.h"

layout(vertices = 3) out;

layout(location = 0) in vec3 in_position[];
layout(location = 1) flat in uint in_triangle[];

layout(location = 0) out vec3 out_position[];
layout(location = 1) patch out uint patch_triangle;

#include "shooters.h"
layout(push_constant) uniform Push { VisibilityPush params; };

#include "stereographic.h"

void main() {
  out_position[gl_InvocationID] = in_position[gl_InvocationID];
  if (gl_InvocationID != 0) return;
  patch_triangle = in_triangle[0];
  const Shooter s = shooter_at(params.slot);
  vec3 local[3];
  for (int k = 0; k < 3; ++k) local[k] = to_shooter_frame(s, in_position[k]);
  const bool directional = s.info.x == SHOOTER_DIRECTIONAL;
  // Outer level i is the edge opposite vertex i. An orthographic map bends nothing (the sort
  // pass sends no piece of a directional light here, nor any wholly behind the shooter's plane).
  float finest = 1.0;
  for (int i = 0; i < 3; ++i) {
    const int a = (i + 1) % 3, b = (i + 2) % 3;
    const float level = directional ? 1.0 : edge_level(local[a], local[b], params.max_edge_angle);
    gl_TessLevelOuter[i] = level;
    finest = max(finest, level);
  }
  // Only the triangle's outline decides which pixels it covers: the fragment stage computes each
  // pixel's exact depth from the triangle's plane, so the pieces inside it need no fineness of
  // their own. Half the finest edge's level keeps the band between the outer ring and the first
  // inner ring two edge segments wide, where the bend of the outline (a^2 / 8 per segment) is far
  // too small to fold a piece outside the triangle, and makes about a quarter as many pieces as
  // the full level (lavapipe rasterises every piece on one thread). Not for a triangle that
  // crosses the shooter's plane: the clipper cuts each piece along a chord, so there the inner
  // pieces do make the outline, and coarse ones opened gaps at the map's rim (a closed box let
  // 1.6% of a lamp's light out).
  const bool crosses = !directional && min(min(local[0].z, local[1].z), local[2].z) <= 0.0;
  gl_TessLevelInner[0] = crosses ? finest : max(ceil(0.5 * finest), 1.0);
}
