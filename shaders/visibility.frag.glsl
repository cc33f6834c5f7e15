#version 450
// Visibility, fragment stage: the nearest triangle's id per pixel, with its exact depth, and the
// shooter's bit in the visible-triangle mask.
//
// Depth: no quantity interpolates linearly across a triangle under the stereographic map, so
// the rasteriser's interpolated depth is off by up to ~r a^2 / 8 for a piece spanning a radians:
// enough for a ceiling to show through a lamp 0.1 mm below it. Instead each fragment intersects
// its pixel's own ray (the inverse projection of the pixel centre) with its triangle's plane and
// takes that distance (stereographic.h map_depth); the interpolated value is only the fallback
// for planes seen edge-on.
// The map is a buffer, not an attachment: the depth packed above the id, kept by a 64-bit
// atomicMin, as the compute rasterisers keep theirs (visibility_raster.comp.glsl,
// visibility_cast.comp.glsl), so the three paths write one map and need no merge.
// The mask may over-include (a fragment later covered also sets its bit) but never misses a
// triangle that shows in the final map; the receiver pass skips texels of triangles without the
// bit, as the paper skips polygons that fail an occlusion query.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_shader_atomic_int64 : require
#include "gpu_shared.h"

layout(location = 0) flat in uint in_triangle;

#include "shooters.h"
layout(binding = 2, rgba32f) uniform readonly imageBuffer planes;  // unit normal n, n . p
layout(std430, binding = 1) buffer VisibleMask { uint visible_mask[]; };
// As visibility_compute_maps.h: [slot * resolution^2 + y * resolution + x], depth bits << 32 | triangle.
layout(std430, binding = 10) buffer IdMaps { uint64_t id_maps[]; };
layout(push_constant) uniform Push { VisibilityPush params; };

#include "stereographic.h"

void main() {
  const Shooter s = shooter_at(params.slot);
  const float depth = map_depth(s, gl_FragCoord.xy / float(params.map_resolution) * 2.0 - 1.0, imageLoad(planes, int(in_triangle)), gl_FragCoord.z);
  const uvec2 pixel = uvec2(gl_FragCoord.xy);
  const uint index = params.slot * params.resolution * params.resolution + pixel.y * params.resolution + pixel.x;
  const uint64_t packed = (uint64_t(floatBitsToUint(depth)) << 32) | uint64_t(in_triangle);
  // Read first: a pixel some nearer piece already holds needs no atomic.
  if (packed < id_maps[index]) atomicMin(id_maps[index], packed);
  const uint bit = 1u << params.slot;
  // Read first: most fragments find the bit already set and skip the contended atomic.
  if ((visible_mask[in_triangle] & bit) == 0u) atomicOr(visible_mask[in_triangle], bit);
}
