#version 450
// Visibility, fragment stage: the nearest triangle's id per pixel, with its exact depth, and the
// shooter's bit in the visible-triangle mask.
//
// Depth: no quantity interpolates linearly across a triangle under the stereographic map, so
// the rasteriser's interpolated depth is off by up to ~r a^2 / 8 for a piece spanning a radians:
// enough for a ceiling to show through a lamp 0.1 mm below it. Instead each fragment intersects
// its pixel's own ray (the inverse projection of the pixel centre) with its triangle's plane and
// writes that distance (stereographic.h map_depth); the interpolated value is only the fallback
// for planes seen edge-on.
// The mask may over-include (a fragment later covered also sets its bit) but never misses a
// triangle that shows in the final map; the receiver pass skips texels of triangles without the
// bit, as the paper skips polygons that fail an occlusion query.
#extension GL_GOOGLE_include_directive : require
#include "gpu_shared.h"

layout(location = 0) flat in uint in_triangle;
layout(location = 0) out uint out_id;

#include "shooters.h"
layout(std430, binding = 2) readonly buffer Planes { vec4 planes[]; };  // unit normal n, n . p
layout(std430, binding = 1) buffer VisibleMask { uint visible_mask[]; };
layout(push_constant) uniform Push { VisibilityPush params; };

#include "stereographic.h"

void main() {
  const Shooter s = shooters[params.slot];
  gl_FragDepth = map_depth(s, gl_FragCoord.xy / float(params.map_resolution) * 2.0 - 1.0, planes[in_triangle], gl_FragCoord.z);
  out_id = in_triangle;
  const uint bit = 1u << params.slot;
  // Read first: most fragments find the bit already set and skip the contended atomic.
  if ((visible_mask[in_triangle] & bit) == 0u) atomicOr(visible_mask[in_triangle], bit);
}
