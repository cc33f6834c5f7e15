#version 450
// Visibility, tessellation evaluation: each vertex of the cut triangle through the stereographic
// projection of the shooter's hemisphere. With the unit direction d in the shooter's frame, the
// map position is d.xy / (1 + d.z): the hemisphere lands on the unit disk in one pass. Written
// homogeneously, (d.x, d.y, depth * (1 + d.z), 1 + d.z), so the clipper cuts pieces that cross
// the shooter's plane (clip distance d.z) in homogeneous space, where the vertices behind the
// plane are still finite. (A map reaching below the horizon, to keep the clipper's chords out
// of the hemisphere, drew the shooter's own plane around the eye as one polygon over the whole
// disk; receivers.comp.glsl and shot_scale.comp.glsl allow for the rim instead.) Depth is the distance from the eye over the depth range.
// A directional light uses an orthographic map instead: xy over the scene's bounding sphere,
// depth the distance from a plane beyond the scene on the light's side.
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

out gl_PerVertex {
  vec4 gl_Position;
  float gl_ClipDistance[1];
};

void main() {
  const vec3 position = gl_TessCoord.x * in_position[0] + gl_TessCoord.y * in_position[1] + gl_TessCoord.z * in_position[2];
  const Shooter s = shooters[params.slot];
  const vec3 local = to_shooter_frame(s, position);
  const float depth_range = s.power.w;
  if (s.info.x == SHOOTER_DIRECTIONAL) {
    gl_Position = vec4(local.xy / s.axis_x.w, -local.z / depth_range, 1.0);
    gl_ClipDistance[0] = 1.0;
  } else {
    const float r = length(local);
    const vec3 d = local / max(r, 1e-30);
    const float w = 1.0 + d.z;
    gl_Position = vec4(d.x, d.y, (r / depth_range) * w, w);
    gl_ClipDistance[0] = d.z;
  }
  out_triangle = patch_triangle;
}
