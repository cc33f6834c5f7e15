#version 450
// Visibility, the cut pieces: those the sort marked PIECE_CAST for a shooter (near it: an edge
// subtends more than max_edge_angle), found pixel by pixel here
// instead of being cut by the tessellation stages. A pixel centre's ray (the inverse projection,
// stereographic.h map_ray, in the shooter's frame) lies inside a piece exactly when it is on the
// inner side of the three planes through the eye and each edge, so the piece's true outline,
// bent by the stereographic map, needs no segments: no chords at the map's rim, and no draw
// stages, which lavapipe runs on one thread (0.5 ms a map for the Cornell box's walls next to the
// shooter, docs/performance.md). The depth is the ray's exact distance to the piece's plane, as
// the fragment stage's (map_depth). Pixels go to the map with the compute rasteriser's 64-bit
// atomicMin (visibility_raster.comp.glsl).
//
// Which pixels to test: the box of the piece's image, bounded by the images of its three edges,
// which the stereographic map takes to circular arcs (add_arc). Workgroups per (slot, cluster)
// with such pieces, as the sort listed them (an indirect dispatch, so a large mesh pays nothing
// for its far clusters): its pieces one after another, the invocations over the box's pixels,
// each workgroup over its own chunk of kChunkPixels of every box.
//
// Why chunks: lavapipe ends every loop of an invocation once all its loops together have run
// 65535 iterations (LP_MAX_TGSI_LOOP_ITERATIONS, one counter for the whole shader), silently.
// One workgroup per (slot, cluster) over whole boxes made 64k iterations per piece that fills a
// 2048^2 map, so a closed box's maps came out 40% empty there and light escaped, and the
// Cornell box lost pieces at 1024^2 (tests/unit/analytic_test.cpp). Now each iteration tests
// kPixelsPerStep pixels, and a workgroup at most kChunkPixels of each box: at most
// CAST_STEPS_PER_PIECE (896) iterations per piece, about 57k for a record's 64 pieces.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_shader_atomic_int64 : require
#include "gpu_shared.h"

layout(local_size_x = SORT_CLUSTER_PIECES) in;
// Pixels per iteration (at most 8): more halves the iterations, fewer is faster where a box
// needs few (VisibilityPass::VisibilityPass picks it from the maps' side).
layout(constant_id = 0) const uint kPixelsPerStep = 2u;
const uint kChunkPixels = CAST_STEPS_PER_PIECE * kPixelsPerStep * SORT_CLUSTER_PIECES;

#include "shooters.h"
#include "visibility_compute_maps.h"
// The sort's list of (slot, cluster) with cast pieces (w entries): workgroup i takes entries i,
// i + workgroups, ...
layout(std430, binding = 11) readonly buffer CastWork { uvec4 cast_dispatch; uint cast_work[]; };

#include "stereographic.h"

// The map position of a direction of any length (not opposite the axis).
vec2 to_map(vec3 d) { return d.xy / (length(d) + d.z); }

// Grows [lo, hi] by the image of the edge from a to b (the great circle's plane: normal n =
// a x b). The stereographic map takes a great circle to a circle (a line through the centre if
// it holds the axis), so the arc's box is its ends' and those of the circle's four extreme points
// that lie on the arc, between a and b.
void add_arc(vec3 a, vec3 b, vec3 n, inout vec2 lo, inout vec2 hi) {
  const vec2 pa = to_map(a), pb = to_map(b);
  lo = min(lo, min(pa, pb)), hi = max(hi, max(pa, pb));
  if (abs(n.z) < 1e-6 * length(n)) return;
  // 2x n.x + 2y n.y + (1 - x^2 - y^2) n.z = 0: centre n.xy / n.z, radius^2 = |centre|^2 + 1.
  const vec2 centre = n.xy / n.z;
  const float radius = sqrt(dot(centre, centre) + 1.0);
  const vec2 extremes[4] = vec2[4](vec2(radius, 0.0), vec2(-radius, 0.0), vec2(0.0, radius), vec2(0.0, -radius));
  for (uint e = 0u; e < 4u; ++e) {
    const vec2 p = centre + extremes[e];
    const vec3 d = map_to_direction(p);
    if (dot(cross(a, d), n) >= 0.0 && dot(cross(d, b), n) >= 0.0) lo = min(lo, p), hi = max(hi, p);
  }
}

// One piece as its pixel tests need it, set up once per piece.
struct CastPiece {
  ivec2 from;           // its box's first pixel
  int width;            // the box's width, pixels
  float inverse_width;  // 1 / width
  float pixels;         // the map's side
  vec3 n0, n1, n2;      // the planes through the eye and each edge, in the shooter's frame
  vec3 margins;         // each edge's inclusive margin, in the units of its plane's normal
  float orientation;    // the sign that puts the planes' normals inside
  vec3 plane_normal;    // the piece's plane in the shooter's frame: plane_normal . x = plane_offset
  float plane_offset;
  float depth_range;    // the shooter's (Shooter.power.w)
  uint triangle, map_base;
};

// Tests pixel q of the piece's box (row by row) and keeps the piece there where it is the
// nearest yet; true where the piece covers the pixel.
bool cast_pixel(const CastPiece c, uint q) {
  // The row without an integer division (a SIMD division is lane by lane on the CPU): from a
  // float reciprocal, corrected by one either way.
  int row = int(float(q) * c.inverse_width);
  row -= int(row * c.width > int(q));
  row += int((row + 1) * c.width <= int(q));
  const ivec2 pixel = c.from + ivec2(int(q) - row * c.width, row);
  const vec2 xy = (vec2(pixel) + 0.5) / c.pixels * 2.0 - 1.0;
  // The unit direction of the pixel's ray; the map's disk only.
  const float r2 = dot(xy, xy);
  const vec3 ray = map_to_direction(xy);
  const float towards = dot(c.plane_normal, ray);
  const bool inside = r2 < 1.0 && dot(ray, c.n0) * c.orientation >= -c.margins.x && dot(ray, c.n1) * c.orientation >= -c.margins.y &&
                      dot(ray, c.n2) * c.orientation >= -c.margins.z && abs(towards) > 1e-4;
  if (!inside) return false;
  const float depth = clamp(c.plane_offset / towards / c.depth_range, 0.0, 1.0);
  const uint64_t packed = (uint64_t(floatBitsToUint(depth)) << 32) | uint64_t(c.triangle);
  // Read first: a pixel some nearer piece already holds needs no atomic (lane by lane on the CPU).
  const uint index = c.map_base + uint(pixel.y) * params.resolution + uint(pixel.x);
  if (packed < id_maps[index]) atomicMin(id_maps[index], packed);
  return true;
}

void main() {
  const uint lane = gl_LocalInvocationID.x;
  // One record per workgroup (no loop over records: see above), and one chunk of its boxes.
  const uint entry = gl_WorkGroupID.z * 65535u + gl_WorkGroupID.x;
  const uint chunk_first = gl_WorkGroupID.y * kChunkPixels;
  if (entry < cast_dispatch.w) {
    const uint slot = cast_work[entry] >> 27, cluster = cast_work[entry] & 0x7ffffffu;
    const uvec2 cut = piece_classes[PIECE_CLASS_WORDS * (slot * params.group_count * VISIBILITY_SORT_GROUP_SIZE + cluster) + 3u];
    const Shooter s = shooters[slot];
    if (s.info.x == SHOOTER_DIRECTIONAL) return;  // an orthographic map bends nothing: never cut
    const uint side = shooter_map_side(s, params.resolution);
    const float pixels = float(side);
    const uint map_base = slot * params.resolution * params.resolution;
    const uint bit = 1u << slot;
    // The cluster's cut pieces for this shooter, one after another (the same for every invocation).
    for (uvec2 todo = cut; todo != uvec2(0u); ) {
      const uint k = todo.x != 0u ? findLSB(todo.x) : 32u + findLSB(todo.y);
      if (k < 32u) todo.x &= todo.x - 1u; else todo.y &= todo.y - 1u;
      const uint piece = cluster * SORT_CLUSTER_PIECES + k;
      // The corners from the eye, in the shooter's frame, and the planes through the eye and
      // each edge (their normals point inside for a counter-clockwise view from the eye).
      vec3 a[3];
      for (uint c = 0u; c < 3u; ++c) a[c] = to_shooter_frame(s, corners[3u * piece + c].xyz);
      const uint triangle = floatBitsToUint(corners[3u * piece].w);
      const vec3 n0 = cross(a[1], a[2]), n1 = cross(a[2], a[0]), n2 = cross(a[0], a[1]);
      const float volume = dot(a[0], n0);  // the eye in the piece's plane: seen edge-on, no pixel
      const float orientation = volume < 0.0 ? -1.0 : 1.0;
      // Edges inclusive by 1/1024 of a pixel at the map's centre (2 / side radians), as the
      // compute rasteriser's: two pieces sharing an edge leave no centre between them.
      const float margin = 2.0 / (1024.0 * pixels);
      const float m0 = margin * length(n0), m1 = margin * length(n1), m2 = margin * length(n2);
      // The piece's plane in the shooter's frame: n_l . x = w_l.
      const vec4 plane = planes[triangle];
      const vec3 plane_normal = vec3(dot(plane.xyz, s.axis_x.xyz), dot(plane.xyz, s.axis_y.xyz), dot(plane.xyz, s.axis_z.xyz));
      const float plane_offset = plane.w - dot(plane.xyz, shooter_eye(s));
      // The piece's box on the map: its three arcs'. A corner near the point opposite the axis
      // maps far out (to infinity at it): the whole map then.
      vec2 lo = vec2(1e30), hi = vec2(-1e30);
      const float lowest = min(min(a[0].z / length(a[0]), a[1].z / length(a[1])), a[2].z / length(a[2]));
      if (lowest < -0.9) {
        lo = vec2(-1.0), hi = vec2(1.0);
      } else {
        add_arc(a[1], a[2], n0, lo, hi);
        add_arc(a[2], a[0], n1, lo, hi);
        add_arc(a[0], a[1], n2, lo, hi);
        lo = max(lo, vec2(-1.0)), hi = min(hi, vec2(1.0));
      }
      // Pixel centres k + 0.5 in the box, one pixel of margin.
      const ivec2 from = max(ivec2(floor((lo * 0.5 + 0.5) * pixels - 1.5)), ivec2(0));
      const ivec2 to = min(ivec2(ceil((hi * 0.5 + 0.5) * pixels + 0.5)), ivec2(int(side) - 1));
      const ivec2 span = max(to - from + 1, ivec2(0));
      const uint candidates = abs(volume) > 0.0 ? min(uint(span.x * span.y), chunk_first + kChunkPixels) : 0u;
      bool covered_any = false;
      const CastPiece piece_setup = CastPiece(from, span.x, 1.0 / float(max(span.x, 1)), pixels, n0, n1, n2, vec3(m0, m1, m2),
                                              orientation, plane_normal, plane_offset, s.power.w, triangle, map_base);
      // kPixelsPerStep pixels per iteration, written out (the compiler drops those past it): fewer
      // iterations for lavapipe to count against its limit (above).
      for (uint q = chunk_first + lane; q < candidates; q += kPixelsPerStep * SORT_CLUSTER_PIECES) {
#define CAST_AT(k) \
  if ((k) < kPixelsPerStep && q + (k) * SORT_CLUSTER_PIECES < candidates && cast_pixel(piece_setup, q + (k) * SORT_CLUSTER_PIECES)) covered_any = true;
        CAST_AT(0u) CAST_AT(1u) CAST_AT(2u) CAST_AT(3u) CAST_AT(4u) CAST_AT(5u) CAST_AT(6u) CAST_AT(7u)
#undef CAST_AT
      }
      if (covered_any && (visible_mask[triangle] & bit) == 0u) atomicOr(visible_mask[triangle], bit);
    }
  }
}
