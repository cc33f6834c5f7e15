#version 450
// Visibility, the small pieces: those the sort marked PIECE_SMALL for a shooter (wholly in front
// of its plane, within small_pixels pixels of its map each way: whole far clusters, and single
// pieces of the clusters it decides piece by piece) rasterised here instead of by the draw stages. lavapipe's vertex and set-up stages run on one thread and cost
// about 0.3 us per triangle even when it covers no pixel; most of a large scene's pieces are
// that small from any one shooter (docs/performance.md, "Visibility: small pieces").
//
// One invocation per piece, looping over the batch's shooters and, where the piece is small for
// that shooter, over the pixel centres in its box. A centre inside the piece's corners'
// triangle (edges inclusive, so two small pieces sharing an edge leave no pixel between them)
// gets the piece's depth, as the fragment stage computes it (stereographic.h map_depth), packed
// above its triangle's id: one 64-bit atomicMin keeps the nearest, and the smaller id at equal
// depths, whatever the order. The draws' fragment stage and the cut pieces' pass write the same
// map alike, so it holds the nearest of every path. The visible-triangle mask gets the shooter's
// bit from every piece that covered a centre, as the fragment stage sets it.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_shader_atomic_int64 : require
#include "gpu_shared.h"

layout(local_size_x = SORT_CLUSTER_PIECES) in;

#include "shooters.h"
#include "visibility_compute_maps.h"

#include "stereographic.h"

float cross2(vec2 a, vec2 b) { return a.x * b.y - a.y * b.x; }

void main() {
  // One workgroup per cluster, one invocation per piece, the batch's shooters in a loop: the
  // lanes of a subgroup hold neighbouring pieces of one cluster, alike in size, so the loop over
  // pixel centres (as long as its widest lane's) wastes little, and the corners load once.
  const uint cluster = gl_WorkGroupID.x, k = gl_LocalInvocationID.x;
  const uint piece = cluster * SORT_CLUSTER_PIECES + k;
  const bool real = piece < params.piece_count;
  vec4 corner[3];
  for (uint c = 0u; c < 3u; ++c) corner[c] = real ? corner_at(int(3u * piece + c)) : vec4(0.0);
  const uint triangle = floatBitsToUint(corner[0].w);
  const vec4 plane = real ? imageLoad(planes, int(triangle)) : vec4(0.0, 0.0, 1.0, 0.0);
  for (uint slot = 0u; slot < params.shooter_count; ++slot) {
    const uvec2 bits = piece_classes[PIECE_CLASS_WORDS * (slot * params.group_count * VISIBILITY_SORT_GROUP_SIZE + cluster)];
    const bool small = real && ((k < 32u ? bits.x >> k : bits.y >> (k - 32u)) & 1u) != 0u;
    const Shooter s = shooter_at(slot);
    const uint side = shooter_map_side(s, params.resolution);
    const float pixels = float(side);
    vec2 p[3];   // pixels
    float z[3];  // the rasteriser's depth (clip z / w), for map_depth's fallback
    for (uint c = 0u; c < 3u; ++c) {
      float clip_distance;
      const vec4 clip = map_position(s, corner[c].xyz, clip_distance);
      p[c] = (clip.xy / clip.w * 0.5 + 0.5) * pixels;
      z[c] = clip.z / clip.w;
    }
    const float area2 = cross2(p[1] - p[0], p[2] - p[0]);
    const float orientation = area2 < 0.0 ? -1.0 : 1.0;
    // The pixel centres k + 0.5 in the box, within the map.
    const vec2 lo = min(min(p[0], p[1]), p[2]), hi = max(max(p[0], p[1]), p[2]);
    const ivec2 from = max(ivec2(ceil(lo - 0.5)), ivec2(0));
    const ivec2 to = min(ivec2(floor(hi - 0.5)), ivec2(int(side) - 1));
    const ivec2 span = max(to - from + 1, ivec2(0));
    // A loop no lane enters costs nothing; lavapipe runs both sides of a branch.
    const uint candidates = small && area2 != 0.0 ? uint(span.x * span.y) : 0u;
    // Edges inclusive with a margin of 1/1024 pixel, over the float rounding here and the draw
    // stages' snapping (an extra centre on a shared edge costs nothing: the nearer stays).
    const float margin0 = length(p[2] - p[1]) / 1024.0, margin1 = length(p[0] - p[2]) / 1024.0,
                margin2 = length(p[1] - p[0]) / 1024.0;
    const uint map_base = slot * params.resolution * params.resolution;
    bool covered_any = false;
    for (uint q = 0u; q < candidates; ++q) {
      const ivec2 pixel = from + ivec2(int(q % uint(span.x)), int(q / uint(span.x)));
      const vec2 centre = vec2(pixel) + 0.5;
      // Each edge's function, positive inside; divided by area2 they are the barycentrics.
      const float e0 = cross2(p[2] - p[1], centre - p[1]) * orientation;
      const float e1 = cross2(p[0] - p[2], centre - p[2]) * orientation;
      const float e2 = cross2(p[1] - p[0], centre - p[0]) * orientation;
      if (e0 >= -margin0 && e1 >= -margin1 && e2 >= -margin2) {
        const float interpolated = (e0 * z[0] + e1 * z[1] + e2 * z[2]) / abs(area2);
        const float depth = map_depth(s, centre / pixels * 2.0 - 1.0, plane, clamp(interpolated, 0.0, 1.0));
        const uint64_t packed = (uint64_t(floatBitsToUint(depth)) << 32) | uint64_t(triangle);
        atomicMin(id_maps[map_base + uint(pixel.y) * params.resolution + uint(pixel.x)], packed);
        covered_any = true;
      }
    }
    const uint bit = 1u << slot;
    if (covered_any && (visible_mask[triangle] & bit) == 0u) atomicOr(visible_mask[triangle], bit);
  }
}
