#version 450
// Visibility, sort: which pieces of the visibility mesh each shooter's map draws, and by which
// path. Per (piece, shooter), as the tessellation control stage would decide it:
//   PIECE_CULLED  wholly behind the plane through the eye (the shooter's own surface among
//                 them): nothing of it reaches the hemisphere's map;
//   PIECE_WHOLE   no edge subtends more than max_edge_angle (every edge level 1, or a
//                 directional light's orthographic map, which bends nothing): the tessellation
//                 stages would leave it whole, so it is drawn without them;
//   PIECE_CUT     drawn through the tessellation stages;
//   PIECE_CAST    one that would be cut, with cast_cut: visibility_cast.comp.glsl finds its
//                 pixels by their rays instead.
// A far cluster wholly in front of the plane whose longest edge spans fewer than small_pixels
// pixels of the map is PIECE_SMALL: listed for no draw, its pieces are rasterised in compute
// (visibility_raster.comp.glsl), since lavapipe's draw stages cost about 0.3 us a triangle
// however few pixels it covers. The counting run records each cluster's class for that pass.
// The mesh is split into clusters of SORT_CLUSTER_PIECES consecutive pieces with a bounding
// sphere and longest edge each, and one invocation decides a whole cluster where it can:
// wholly behind the plane (culled), or far enough that its longest edge cannot subtend
// max_edge_angle (whole). Only the clusters near the eye look at their pieces one by one (in a
// loop whose trip count is zero elsewhere: lavapipe runs both sides of a branch, but not a loop
// that no lane enters). Deciding every piece alone cost lavapipe 39 ms per shooter on the atrium.
//
// Run twice with the same grid (x: clusters, y: the batch's shooters): the counting run decides
// the pieces of the clusters it takes one by one (keeping a bit per piece and class) and writes each
// workgroup's number of WHOLE and CUT pieces; visibility_scan.comp.glsl turns them into offsets;
// the writing run (kWrite) lists each piece at its offset plus its rank in the workgroup. The
// lists keep the mesh's order, so a map is the same from run to run (equal depths resolve by
// draw order). WHOLE pieces fill a shooter's list from the front, the CUT ones follow them.
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#include "gpu_shared.h"

layout(constant_id = 0) const uint kWrite = 0;  // 0: count, 1: write the lists

layout(local_size_x = VISIBILITY_SORT_GROUP_SIZE) in;

#include "shooters.h"
#include "visibility_corners.h"
layout(std430, binding = 4) writeonly buffer DrawnPieces { uint drawn_pieces[]; };
layout(std430, binding = 5) buffer GroupCounts { uvec2 group_counts[]; };  // [slot * group_count + g]: (whole, cut)
layout(std430, binding = 6) readonly buffer GroupOffsets { uvec2 group_offsets[]; };  // the scan's, the same index
layout(binding = 8, rgba32f) uniform readonly imageBuffer cluster_bounds;  // per cluster: (centre, radius), (longest edge, 0, 0, 0)
// [PIECE_CLASS_WORDS (slot * group_count * VISIBILITY_SORT_GROUP_SIZE + cluster) + c]: which of its
// pieces (bit k: piece first + k) are, for this shooter, c = 0: the compute rasteriser's; 1: whole;
// 2: cut; 3: cast (the last three only for a cluster decided piece by piece)
layout(std430, binding = 9) buffer PieceClasses { uvec2 piece_classes[]; };
// The (slot, cluster) records with PIECE_CAST pieces, for visibility_cast.comp.glsl's indirect
// dispatch: w counts them; record e is the workgroups (e % 65535, c, e / 65535) for every chunk
// c < y, so x is at most 65535 (the smallest maxComputeWorkGroupCount allowed), z counts the
// runs of 65535 and y is the most chunks a record needs (x, y, z and w reset to 0 before the
// counting run). Entries: x slot << 27 | cluster; y the chunks the record's largest box needs;
// zw its pieces whose boxes need more than one (bit k: piece first + k), the only ones the
// workgroups of chunks past the first set up.
layout(std430, binding = 11) buffer CastWork { uvec4 cast_dispatch; uvec4 cast_work[]; };

layout(push_constant) uniform Push { VisibilitySortPush params; };

#include "stereographic.h"
#include "cast_box.h"

// Does the edge from a to b (shooter frame) subtend more than max_edge_angle? By the chord
// between the unit directions, |da - db| = 2 sin(angle / 2), against the push's chord: no arc
// sine. (Where this and the tessellation control stage's edge_level disagree by rounding, a
// piece drawn whole has an edge at the very limit the cut path allows a segment, or a piece
// sent to be cut is left whole there: the map is as good either way.)
bool bends(vec3 da, vec3 db) {
  const vec3 chord = da - db;
  return dot(chord, chord) > params.max_chord2;
}

uint piece_class(const Shooter s, uint piece, float side) {
  vec3 d[3];
  bool behind = true, in_front = true;
  vec2 lo = vec2(1e30), hi = vec2(-1e30);
  for (uint k = 0u; k < 3u; ++k) {
    const vec3 local = to_shooter_frame(s, corner_at(int(3u * piece + k)).xyz);
    behind = behind && local.z < 0.0;
    in_front = in_front && local.z > 0.0;
    d[k] = local * inversesqrt(max(dot(local, local), 1e-30));
    const vec2 at = d[k].xy / (1.0 + d[k].z);  // its map position (stereographic.h)
    lo = min(lo, at), hi = max(hi, at);
  }
  if (behind) return PIECE_CULLED;
  if (bends(d[1], d[2]) || bends(d[2], d[0]) || bends(d[0], d[1])) return params.cast_cut != 0u ? PIECE_CAST : PIECE_CUT;
  // Wholly in front and within small_pixels pixels each way: the compute rasteriser's.
  const vec2 extent = (hi - lo) * 0.5 * side;
  return in_front && max(extent.x, extent.y) < params.small_pixels ? PIECE_SMALL : PIECE_WHOLE;
}

// The chunks of the cast pass a PIECE_CAST piece's box needs (visibility_cast.comp.glsl): its
// blocks (or pixels) over a chunk's, from the box grown by a pixel each way, so that the cast's
// own box, the same formulas in another shader, cannot need more where its rounding differs.
uint cast_chunks(const Shooter s, uint piece, uint side) {
  const vec3 a0 = to_shooter_frame(s, corner_at(int(3u * piece)).xyz), a1 = to_shooter_frame(s, corner_at(int(3u * piece + 1u)).xyz),
             a2 = to_shooter_frame(s, corner_at(int(3u * piece + 2u)).xyz);
  ivec2 from, to;
  cast_box(a0, a1, a2, cross(a1, a2), cross(a2, a0), cross(a0, a1), side, from, to);
  const uvec2 units = (uvec2(max(to - from + 3, ivec2(0))) + params.cast_unit_side - 1u) / params.cast_unit_side;
  return (units.x * units.y + params.cast_chunk_units - 1u) / params.cast_chunk_units;
}

// Per subgroup: its (whole, cut) counts.
shared uvec2 shared_counts[VISIBILITY_SORT_GROUP_SIZE];

void main() {
  const uint cluster = gl_GlobalInvocationID.x, slot = gl_WorkGroupID.y, group = gl_WorkGroupID.x;
  const Shooter s = shooter_at(slot);
  const float side = float(shooter_map_side(s, params.resolution));
  const uint first = cluster * SORT_CLUSTER_PIECES;
  const uint pieces = first < params.piece_count ? min(params.piece_count - first, SORT_CLUSTER_PIECES) : 0u;
  uint cluster_class = PIECE_CUT;  // for the cluster: decide piece by piece
  if (pieces == 0u) {
    cluster_class = PIECE_CULLED;
  } else if (s.info.x == SHOOTER_DIRECTIONAL) {
    // The longest edge in pixels: the map's half side per unit of its half extent.
    const float longest_pixels = imageLoad(cluster_bounds, int(2u * cluster + 1u)).x / s.axis_x.w * 0.5 * side;
    cluster_class = longest_pixels < params.small_pixels ? PIECE_SMALL : PIECE_WHOLE;
  } else {
    const vec4 sphere = imageLoad(cluster_bounds, int(2u * cluster));  // centre, radius
    const float longest_edge = imageLoad(cluster_bounds, int(2u * cluster + 1u)).x;
    const vec3 centre = to_shooter_frame(s, sphere.xyz);
    const float radius = sphere.w * 1.001 + 1e-6;  // the corners' own rounding
    // Every point of the cluster is at least (distance - radius) from the eye, and a segment of
    // length L no nearer than d subtends at most 2 atan(L / 2d) < L / d: if even the longest
    // edge stays under the angle there, no piece is cut. Its pieces behind the plane are then
    // drawn whole and clipped away; only clusters near the eye go piece by piece.
    const float nearest = length(centre) - radius;
    // A pixel spans 2 / side radians at the map's rim and twice that at its centre, so an edge
    // under small_pixels x 2 / side at the nearest distance spans under small_pixels pixels.
    // A cluster across the plane goes piece by piece where the rasteriser may take some.
    if (centre.z < -radius) cluster_class = PIECE_CULLED;
    else if (nearest > 0.0 && longest_edge < nearest * params.whole_angle)
      cluster_class = centre.z > radius && longest_edge < nearest * params.small_pixels * 2.0 / side ? PIECE_SMALL
                      : centre.z > radius || params.small_pixels == 0.0                           ? PIECE_WHOLE
                                                                                                  : PIECE_CUT;
  }
  const uint one_by_one = cluster_class == PIECE_CUT ? pieces : 0u;
  // The cluster's pieces by class, one bit each: for the compute rasteriser (all of a small
  // cluster), and the whole and cut ones of a cluster decided piece by piece, which the counting
  // run decides and the writing run only reads back.
  uvec2 small_bits = cluster_class == PIECE_SMALL ? uvec2(pieces >= 32u ? ~0u : (1u << pieces) - 1u,
                                                          pieces >= 64u ? ~0u : pieces > 32u ? (1u << (pieces - 32u)) - 1u : 0u)
                                                  : uvec2(0u);
  uvec2 whole_bits = uvec2(0u), cut_bits = uvec2(0u), cast_bits = uvec2(0u), big_cast_bits = uvec2(0u);
  uint cast_record_chunks = 1u;
  const uint record = PIECE_CLASS_WORDS * (slot * params.group_count * VISIBILITY_SORT_GROUP_SIZE + cluster);
  if (kWrite == 0u) {
    for (uint k = 0u; k < one_by_one; ++k) {
      const uint cls = piece_class(s, first + k, side), bit = 1u << (k % 32u);
      if (cls == PIECE_SMALL) small_bits[k / 32u] |= bit;
      if (cls == PIECE_WHOLE) whole_bits[k / 32u] |= bit;
      if (cls == PIECE_CUT) cut_bits[k / 32u] |= bit;
      if (cls == PIECE_CAST) cast_bits[k / 32u] |= bit;
    }
    // Where the whole map fits one chunk (maps to 318^2 by blocks on lavapipe) so does every box,
    // and no box is worked out: in a loop no invocation enters, which lavapipe skips (behind a
    // branch, the same test made the lit 2CylinderEngine's maps at 256^2 10% slower).
    const uint map_units = (uint(side) + 2u + params.cast_unit_side - 1u) / params.cast_unit_side;
    const uint sized = map_units * map_units > params.cast_chunk_units ? one_by_one : 0u;
    for (uint k = 0u; k < sized; ++k) {
      const uint bit = 1u << (k % 32u);
      if ((cast_bits[k / 32u] & bit) == 0u) continue;
      const uint chunks = cast_chunks(s, first + k, uint(side));
      if (chunks > 1u) big_cast_bits[k / 32u] |= bit;
      cast_record_chunks = max(cast_record_chunks, chunks);
    }
    piece_classes[record] = small_bits;
    piece_classes[record + 1u] = whole_bits;
    piece_classes[record + 2u] = cut_bits;
    piece_classes[record + 3u] = cast_bits;
    if (cast_bits != uvec2(0u)) {
      const uint entry = atomicAdd(cast_dispatch.w, 1u);
      cast_work[entry] = uvec4(slot << 27 | cluster, cast_record_chunks, big_cast_bits);
      atomicMax(cast_dispatch.x, min(entry + 1u, 65535u));
      atomicMax(cast_dispatch.y, cast_record_chunks);
      atomicMax(cast_dispatch.z, entry / 65535u + 1u);
    }
  } else if (one_by_one > 0u) {
    whole_bits = piece_classes[record + 1u];
    cut_bits = piece_classes[record + 2u];
  }
  const uvec2 mine = cluster_class == PIECE_WHOLE ? uvec2(pieces, 0u)
                                                  : uvec2(bitCount(whole_bits.x) + bitCount(whole_bits.y), bitCount(cut_bits.x) + bitCount(cut_bits.y));
  const uvec2 in_subgroup = subgroupAdd(mine);
  if (subgroupElect()) shared_counts[gl_SubgroupID] = in_subgroup;
  barrier();
  const uint index = slot * params.group_count + group;
  if (kWrite == 0u) {
    if (gl_LocalInvocationID.x == 0u) {
      uvec2 total = uvec2(0u);
      for (uint g = 0u; g < gl_NumSubgroups; ++g) total += shared_counts[g];
      group_counts[index] = total;
    }
    return;
  }
  uvec2 next = group_offsets[index] + subgroupExclusiveAdd(mine);
  for (uint g = 0u; g < gl_SubgroupID; ++g) next += shared_counts[g];
  const uint list = slot * params.piece_count;
  const uint whole_pieces = cluster_class == PIECE_WHOLE ? pieces : 0u;
  for (uint k = 0u; k < whole_pieces; ++k) drawn_pieces[list + next.x + k] = first + k;
  for (uint k = 0u; k < one_by_one; ++k) {
    const uint bit = 1u << (k % 32u);
    if ((whole_bits[k / 32u] & bit) != 0u) drawn_pieces[list + next.x++] = first + k;
    if ((cut_bits[k / 32u] & bit) != 0u) drawn_pieces[list + next.y++] = first + k;
  }
}
