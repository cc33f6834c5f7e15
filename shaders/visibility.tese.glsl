#version 450
// Visibility, tessellation evaluation: each vertex of the cut piece through the stereographic
// projection of the shooter's hemisphere (stereographic.h map_position): the hemisphere lands
// on the unit disk in one pass, and the clipper cuts what crosses the shooter's plane. (A map
// reaching below the horizon, to keep the clipper's chords out of the hemisphere, drew the
// shooter's own plane around the eye as one polygon over the whole disk; receivers.comp.glsl
// and shot_scale.comp.glsl allow for the rim instead.)
#extension GL_GOOGLE_include_directive : require
#include "gpu_shared.h"

// Equal spacing: an edge's vertices depend only on its level, so neighbours match exactly.
layout(triangles, equal_spacing, ccw) in;

layout(location = 0) in vec3 in_position[];
layout(location = 1) patch in uint patch_triangle;

layout(location = 0) flat out uint out_triangle;

#include "shooters.h"
layout(push_constant) uniform Push { VisibilityPush params; };

#include "stereographic.h"

#include "map_vertex.h"

void main() {
  const vec3 position = gl_TessCoord.x * in_position[0] + gl_TessCoord.y * in_position[1] + gl_TessCoord.z * in_position[2];
  gl_Position = map_position(shooter_at(params.slot), position, gl_ClipDistance[0]);
  out_triangle = patch_triangle;
}
