#version 450
// Visibility, vertex stage of the cut path: hands the world-space corners of the pieces the sort
// pass marked PIECE_CUT for this shooter to the tessellation stages, which split each by the
// angle it subtends at the shooter and project the parts (visibility.tesc.glsl,
// visibility.tese.glsl). The corners are pulled from storage texel buffers (visibility_pull.h).
#extension GL_GOOGLE_include_directive : require
#include "gpu_shared.h"

layout(location = 0) out vec3 out_position;
layout(location = 1) flat out uint out_triangle;

layout(push_constant) uniform Push { VisibilityPush params; };

#include "visibility_pull.h"

void main() {
  const vec4 corner = pulled_corner(params.slot, params.piece_count, uint(gl_VertexIndex));
  out_position = corner.xyz;
  out_triangle = floatBitsToUint(corner.w);
}
