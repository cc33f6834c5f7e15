#version 450
// Visibility, vertex stage of the whole path: the pieces the sort pass marked PIECE_WHOLE for
// this shooter (no edge subtends more than max_edge_angle at its eye) projected directly, as
// the tessellation stages would have projected them uncut, without their cost (lavapipe ran
// the atrium's map 4 times faster without the tessellation stages; docs/performance.md).
#extension GL_GOOGLE_include_directive : require
#include "gpu_shared.h"

layout(location = 0) flat out uint out_triangle;

#include "shooters.h"
layout(push_constant) uniform Push { VisibilityPush params; };

#include "stereographic.h"
#include "visibility_pull.h"

#include "map_vertex.h"

void main() {
  const vec4 corner = pulled_corner(params.slot, params.piece_count, uint(gl_VertexIndex));
  gl_Position = map_position(shooter_at(params.slot), corner.xyz, gl_ClipDistance[0]);
  out_triangle = floatBitsToUint(corner.w);
}
