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
// which the stereographic map takes to circular arcs (cast_box.h). By blocks (kBlocks, wherever
// the subgroups are wide enough: VisibilityPass) of CAST_BLOCK x CAST_BLOCK pixels: a
// block whose whole cone of directions lies outside one of the three edge planes
// (block_may_cover) is left out before any of its pixels is tested. On Debian's 2CylinderEngine
// only 3.4% of the boxes' pixels were inside their piece (the pieces next to a shooter on a
// curved surface are slivers along the rim, their boxes wide), and testing the rest was most of
// this pass; 19% of the blocks are kept. The subgroup then tests the kept blocks' pixels
// together, one block at a time (a ballot of its lanes' blocks): lanes testing only their own
// kept blocks mostly idled, and the pass was slower than without blocks. Otherwise every pixel
// of the box. Workgroups per (slot, cluster) with such pieces, as the sort listed them (an
// indirect dispatch, so a large mesh pays nothing for its far clusters): its pieces one after
// another, the invocations over the box, each workgroup over its own chunk of every box, as many
// chunks as the record's largest box needs (the sort counts them with the same cast_box).
//
// Why chunks: lavapipe ends every loop of an invocation once all its loops together have run
// 65535 iterations (LP_MAX_TGSI_LOOP_ITERATIONS, one counter for the whole shader), silently.
// One workgroup per (slot, cluster) over whole boxes made 64k iterations per piece that fills a
// 2048^2 map, so a closed box's maps came out 40% empty there and light escaped, and the
// Cornell box lost pieces at 1024^2 (tests/unit/analytic_test.cpp). Now an invocation runs,
// by blocks, one iteration per block it tests and at most one per kept block of its subgroup,
// or one per kPixelsPerStep pixels, and a workgroup takes at most kChunkBlocks or kChunkPixels
// of each box: at most CAST_STEPS_PER_PIECE (896) iterations per piece, about 57k for a
// record's 64 pieces.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_int64 : require
#extension GL_EXT_shader_atomic_int64 : require
#extension GL_KHR_shader_subgroup_ballot : require
#include "gpu_shared.h"

layout(local_size_x = SORT_CLUSTER_PIECES) in;
// Which pixels a workgroup tests: kBlocks 1, the blocks that may hold the piece, kChunkBlocks of
// each box's; 0, every pixel of kChunkPixels of each box's, kPixelsPerStep per iteration (at most
// 8: more halves the iterations, fewer is faster where a box needs few). VisibilityPass picks,
// and sets kChunkBlocks to CAST_STEPS_PER_PIECE / (1 + subgroup size) per invocation, for the loop
// limit below.
layout(constant_id = 0) const uint kPixelsPerStep = 2u;
layout(constant_id = 2) const uint kChunkBlocks = CAST_STEPS_PER_PIECE / 9u * SORT_CLUSTER_PIECES;
const uint kChunkPixels = CAST_STEPS_PER_PIECE * kPixelsPerStep * SORT_CLUSTER_PIECES;
layout(constant_id = 1) const uint kBlocks = 1u;

#include "shooters.h"
#include "visibility_compute_maps.h"
// The sort's list of (slot, cluster) with cast pieces (w entries): workgroup i takes entries i,
// i + workgroups, ...
layout(std430, binding = 11) readonly buffer CastWork { uvec4 cast_dispatch; uvec4 cast_work[]; };

#include "stereographic.h"
#include "cast_box.h"

// One piece as its pixel tests need it, set up once per piece.
struct CastPiece {
  ivec2 from, to;       // its box's first and last pixel
  int width;            // the box's width, pixels
  float inverse_width;  // 1 / width
  int block_columns;    // the box's width in blocks
  float inverse_block_columns;  // 1 / block_columns
  float pixels;         // the map's side
  vec3 n0, n1, n2;      // the planes through the eye and each edge, in the shooter's frame
  vec3 margins;         // each edge's inclusive margin, in the units of its plane's normal
  vec3 inverse_lengths; // 1 / |n0|, 1 / |n1|, 1 / |n2|
  float margin;         // the margin in radians (margins = margin * |n|)
  float orientation;    // the sign that puts the planes' normals inside
  vec3 plane_normal;    // the piece's plane in the shooter's frame: plane_normal . x = plane_offset
  float plane_offset;
  float depth_range;    // the shooter's (Shooter.power.w)
  uint triangle, map_base;
};

// Pixel q of the piece's box (row by row).
ivec2 box_pixel(const CastPiece c, uint q) {
  // The row without an integer division (a SIMD division is lane by lane on the CPU): from a
  // float reciprocal, corrected by one either way.
  int row = int(float(q) * c.inverse_width);
  row -= int(row * c.width > int(q));
  row += int((row + 1) * c.width <= int(q));
  return c.from + ivec2(int(q) - row * c.width, row);
}

// The first pixel of block b of the piece's box (row by row).
ivec2 block_first_pixel(const CastPiece c, uint b) {
  // The row without an integer division (a SIMD division is lane by lane on the CPU): from a
  // float reciprocal, corrected by one either way.
  int row = int(float(b) * c.inverse_block_columns);
  row -= int(row * c.block_columns > int(b));
  row += int((row + 1) * c.block_columns <= int(b));
  return c.from + int(CAST_BLOCK) * ivec2(int(b) - row * c.block_columns, row);
}

// Can any pixel centre of the block from `first` be inside the piece? False only where every
// direction the block's centres can have lies outside the map's disk or outside one of the
// piece's edge planes, with room to spare for cast_pixel's rounding, so leaving the block out
// changes no pixel. The stereographic map scales lengths on the sphere by 2 / (1 + rho^2), at
// most that at the block's nearest radius, so every centre lies within alpha (radians) of the
// block's centre direction d. For a unit edge normal u at angle beta to d with cos(beta) < 0,
// the largest cosine in that cone is cos(beta - alpha) <= cos(beta) (1 - alpha^2 / 2) + alpha.
bool block_may_cover(const CastPiece c, ivec2 first) {
  const float to_map = 2.0 / c.pixels;  // one pixel in map units
  const vec2 xy = (vec2(first) + 0.5 * float(CAST_BLOCK)) * to_map - 1.0;
  const float half_diagonal = 0.5 * float(CAST_BLOCK - 1u) * 1.41421356 * to_map;  // to the farthest centre
  const float nearest = max(length(xy) - half_diagonal, 0.0);
  if (nearest > 1.0 + 1e-5) return false;
  const float alpha = half_diagonal * 2.0 / (1.0 + nearest * nearest) * 1.001 + 1e-6;
  if (alpha > 0.5) return true;  // too wide a cone for the bound to say much
  const vec3 d = map_to_direction(xy);
  const vec3 cosines = vec3(dot(d, c.n0), dot(d, c.n1), dot(d, c.n2)) * (c.orientation * c.inverse_lengths);
  const vec3 largest = mix(cosines * (1.0 - 0.5 * alpha * alpha) + alpha, vec3(1.0), greaterThanEqual(cosines, vec3(0.0)));
  return all(greaterThanEqual(largest, vec3(-c.margin - 1e-5)));
}

// Tests pixel `pixel` of the piece's box and keeps the piece there where it is the nearest yet;
// true where the piece covers the pixel.
bool cast_pixel(const CastPiece c, ivec2 pixel) {
  if (any(greaterThan(pixel, c.to))) return false;  // the last blocks of a row or column overhang the box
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

// The 16 pixels of block b of the piece's box, two per lane of the subgroup (all must be in; a
// subgroup over 16 leaves its upper lanes idle); true where this lane's covered the piece.
bool cast_block(const CastPiece c, uint b) {
  const ivec2 first = block_first_pixel(c, b);
  const uint block_pixels = CAST_BLOCK * CAST_BLOCK, p0 = gl_SubgroupInvocationID, p1 = p0 + gl_SubgroupSize;
  bool covered = false;
  if (p0 < block_pixels && cast_pixel(c, first + ivec2(p0 % CAST_BLOCK, p0 / CAST_BLOCK))) covered = true;
  if (p1 < block_pixels && cast_pixel(c, first + ivec2(p1 % CAST_BLOCK, p1 / CAST_BLOCK))) covered = true;
  return covered;
}

void main() {
  const uint lane = gl_LocalInvocationID.x;
  // One record per workgroup (no loop over records: see above), and one chunk of its boxes.
  const uint entry = gl_WorkGroupID.z * 65535u + gl_WorkGroupID.x;
  const uint chunk = gl_WorkGroupID.y;  // this workgroup's share of each box
  const uvec4 work = entry < cast_dispatch.w ? cast_work[entry] : uvec4(0u);
  // Past its record's first chunk, a workgroup sets up only the pieces whose boxes reach beyond
  // it, and none past the chunks the record needs (the sort counted them, visibility_sort.comp.glsl):
  // every chunk setting up every piece made maps of 512^2 and more slower by blocks than by
  // pixels, since their chunks are smaller.
  if (chunk < work.y) {
    const uint slot = work.x >> 27, cluster = work.x & 0x7ffffffu;
    const uvec2 cast_bits = piece_classes[PIECE_CLASS_WORDS * (slot * params.group_count * VISIBILITY_SORT_GROUP_SIZE + cluster) + 3u];
    const uvec2 cut = chunk == 0u ? cast_bits : cast_bits & work.zw;
    const Shooter s = shooter_at(slot);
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
      for (uint c = 0u; c < 3u; ++c) a[c] = to_shooter_frame(s, corner_at(int(3u * piece + c)).xyz);
      const uint triangle = floatBitsToUint(corner_at(int(3u * piece)).w);
      const vec3 n0 = cross(a[1], a[2]), n1 = cross(a[2], a[0]), n2 = cross(a[0], a[1]);
      const float volume = dot(a[0], n0);  // the eye in the piece's plane: seen edge-on, no pixel
      const float orientation = volume < 0.0 ? -1.0 : 1.0;
      // Edges inclusive by 1/1024 of a pixel at the map's centre (2 / side radians), as the
      // compute rasteriser's: two pieces sharing an edge leave no centre between them.
      const float margin = 2.0 / (1024.0 * pixels);
      const float m0 = margin * length(n0), m1 = margin * length(n1), m2 = margin * length(n2);
      // The piece's plane in the shooter's frame: n_l . x = w_l.
      const vec4 plane = imageLoad(planes, int(triangle));
      const vec3 plane_normal = vec3(dot(plane.xyz, s.axis_x.xyz), dot(plane.xyz, s.axis_y.xyz), dot(plane.xyz, s.axis_z.xyz));
      const float plane_offset = plane.w - dot(plane.xyz, shooter_eye(s));
      // The piece's box on the map: its three arcs'.
      ivec2 from, to;
      cast_box(a[0], a[1], a[2], n0, n1, n2, side, from, to);
      const ivec2 span = max(to - from + 1, ivec2(0));
      const ivec2 blocks = (span + int(CAST_BLOCK) - 1) / int(CAST_BLOCK);
      const uint chunk_first = chunk * kChunkBlocks, pixel_first = chunk * kChunkPixels;
      const uint block_end = abs(volume) > 0.0 && kBlocks != 0u ? min(uint(blocks.x * blocks.y), chunk_first + kChunkBlocks) : 0u;
      const uint pixel_end = abs(volume) > 0.0 && kBlocks == 0u ? min(uint(span.x * span.y), pixel_first + kChunkPixels) : 0u;
      bool covered_any = false;
      const CastPiece piece_setup =
          CastPiece(from, to, span.x, 1.0 / float(max(span.x, 1)), blocks.x, 1.0 / float(max(blocks.x, 1)), pixels, n0, n1, n2, vec3(m0, m1, m2),
                    1.0 / vec3(length(n0), length(n1), length(n2)), margin, orientation, plane_normal, plane_offset, s.power.w, triangle, map_base);
      // Every pixel: kPixelsPerStep per iteration, written out (the compiler drops those past it).
      for (uint q = pixel_first + lane; q < pixel_end; q += kPixelsPerStep * SORT_CLUSTER_PIECES) {
#define CAST_AT(k)                                                                                                    \
  if ((k) < kPixelsPerStep && q + (k) * SORT_CLUSTER_PIECES < pixel_end &&                                            \
      cast_pixel(piece_setup, box_pixel(piece_setup, q + (k) * SORT_CLUSTER_PIECES)))                                 \
    covered_any = true;
        CAST_AT(0u) CAST_AT(1u) CAST_AT(2u) CAST_AT(3u) CAST_AT(4u) CAST_AT(5u) CAST_AT(6u) CAST_AT(7u)
#undef CAST_AT
      }
      // By blocks: each subgroup tests a run of consecutive blocks, one per lane (the loop's test
      // is the same for all its lanes, so all stay in for the ballot), then the kept ones' pixels
      // one block at a time, two pixels per lane (VisibilityPass needs subgroups of 8 or more).
      for (uint step = chunk_first + gl_SubgroupID * gl_SubgroupSize; step < block_end; step += SORT_CLUSTER_PIECES) {
        const uint b = step + gl_SubgroupInvocationID;
        const bool may_cover = b < block_end && block_may_cover(piece_setup, block_first_pixel(piece_setup, b));
        // One kept block per iteration: two or four per iteration, written out, made lavapipe's
        // code larger and the engine's maps 6% and 10% slower, though fewer iterations would
        // have let a workgroup take more of a box (docs/performance.md).
        for (uvec4 todo = subgroupBallot(may_cover); todo != uvec4(0u);) {
          const uint k = subgroupBallotFindLSB(todo);
          todo[k / 32u] &= ~(1u << (k % 32u));
          if (cast_block(piece_setup, step + k)) covered_any = true;
        }
      }
      if (covered_any && (visible_mask[triangle] & bit) == 0u) atomicOr(visible_mask[triangle], bit);
    }
  }
}
