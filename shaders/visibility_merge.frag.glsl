#version 450
// Visibility, the merge draw: after a map's pieces are drawn, each pixel the small pieces'
// rasteriser covered (visibility_raster.comp.glsl) offers its nearest triangle and depth to the
// depth test, so the map keeps whichever of the two paths is nearer (at equal depths the drawn
// one). The small map is emptied on the way for the next batch.
#extension GL_GOOGLE_include_directive : require
#include "gpu_shared.h"

layout(location = 0) out uint out_id;

// The raster pass's 64-bit values as their two halves: x the triangle, y the depth's bits.
layout(std430, binding = 10) buffer SmallMaps { uvec2 small_maps[]; };
layout(push_constant) uniform Push { VisibilityPush params; };

void main() {
  const uvec2 pixel = uvec2(gl_FragCoord.xy);
  const uint index = params.slot * params.resolution * params.resolution + pixel.y * params.resolution + pixel.x;
  const uvec2 nearest = small_maps[index];
  if (nearest.x == 0xffffffffu) discard;
  small_maps[index] = uvec2(0xffffffffu);
  gl_FragDepth = uintBitsToFloat(nearest.y);
  out_id = nearest.x;
}
