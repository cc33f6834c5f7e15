#version 450
// Visibility, sort: which pieces of the visibility mesh each shooter's map draws, and by which
// path. Per (piece, shooter), as the tessellation control stage would decide it:
//   PIECE_CULLED  wholly behind the plane through the eye (the shooter's own surface among
//                 them): nothing of it reaches the hemisphere's map;
//   PIECE_WHOLE   no edge subtends more than max_edge_angle (every edge level 1, or a
//                 directional light's orthographic map, which bends nothing): the tessellation
//                 stages would leave it whole, so it is drawn without them;
//   PIECE_CUT     drawn through the tessellation stages.
// The mesh is split into clusters of SORT_CLUSTER_PIECES consecutive pieces with a bounding
// sphere and longest edge each, and one invocation decides a whole cluster where it can:
// wholly behind the plane (culled), or far enough that its longest edge cannot subtend
// max_edge_angle (whole). Only the clusters near the eye look at their pieces one by one (in a
// loop whose trip count is zero elsewhere: lavapipe runs both sides of a branch, but not a loop
// that no lane enters). Deciding every piece alone cost lavapipe 39 ms per shooter on the atrium.
//
// Run twice with the same grid (x: clusters, y: the batch's shooters): the counting run writes each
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
layout(std430, binding = 3) readonly buffer Corners { vec4 corners[]; };  // as visibility_pull.h
layout(std430, binding = 4) writeonly buffer DrawnPieces { uint drawn_pieces[]; };
layout(std430, binding = 5) buffer GroupCounts { uvec2 group_counts[]; };  // [slot * group_count + g]: (whole, cut)
layout(std430, binding = 6) readonly buffer GroupOffsets { uvec2 group_offsets[]; };  // the scan's, the same index
layout(std430, binding = 8) readonly buffer ClusterBounds { vec4 cluster_bounds[]; };  // per cluster: (centre, radius), (longest edge, 0, 0, 0)

layout(push_constant) uniform Push { VisibilitySortPush params; };

#include "stereographic.h"

// Does the edge from a to b (shooter frame) subtend more than max_edge_angle? By the chord
// between the unit directions, |da - db| = 2 sin(angle / 2), against the push's chord: no arc
// sine. (Where this and the tessellation control stage's edge_level disagree by rounding, a
// piece drawn whole has an edge at the very limit the cut path allows a segment, or a piece
// sent to be cut is left whole there: the map is as good either way.)
bool bends(vec3 da, vec3 db) {
  const vec3 chord = da - db;
  return dot(chord, chord) > params.max_chord2;
}

uint piece_class(const Shooter s, uint piece) {
  vec3 d[3];
  bool behind = true;
  for (uint k = 0u; k < 3u; ++k) {
    const vec3 local = to_shooter_frame(s, corners[3u * piece + k].xyz);
    behind = behind && local.z < 0.0;
    d[k] = local * inversesqrt(max(dot(local, local), 1e-30));
  }
  if (behind) return PIECE_CULLED;
  return bends(d[1], d[2]) || bends(d[2], d[0]) || bends(d[0], d[1]) ? PIECE_CUT : PIECE_WHOLE;
}

// Per subgroup: its (whole, cut) counts.
shared uvec2 shared_counts[VISIBILITY_SORT_GROUP_SIZE];

void main() {
  const uint cluster = gl_GlobalInvocationID.x, slot = gl_WorkGroupID.y, group = gl_WorkGroupID.x;
  const Shooter s = shooters[slot];
  const uint first = cluster * SORT_CLUSTER_PIECES;
  const uint pieces = first < params.piece_count ? min(params.piece_count - first, SORT_CLUSTER_PIECES) : 0u;
  uint cluster_class = PIECE_CUT;  // for the cluster: decide piece by piece
  if (pieces == 0u) {
    cluster_class = PIECE_CULLED;
  } else if (s.info.x == SHOOTER_DIRECTIONAL) {
    cluster_class = PIECE_WHOLE;
  } else {
    const vec4 sphere = cluster_bounds[2u * cluster];  // centre, radius
    const float longest_edge = cluster_bounds[2u * cluster + 1u].x;
    const vec3 centre = to_shooter_frame(s, sphere.xyz);
    const float radius = sphere.w * 1.001 + 1e-6;  // the corners' own rounding
    // Every point of the cluster is at least (distance - radius) from the eye, and a segment of
    // length L no nearer than d subtends at most 2 atan(L / 2d) < L / d: if even the longest
    // edge stays under the angle there, no piece is cut. Its pieces behind the plane are then
    // drawn whole and clipped away; only clusters near the eye go piece by piece.
    const float nearest = length(centre) - radius;
    if (centre.z < -radius) cluster_class = PIECE_CULLED;
    else if (nearest > 0.0 && longest_edge < nearest * params.whole_angle) cluster_class = PIECE_WHOLE;
  }
  uvec2 mine = cluster_class == PIECE_WHOLE ? uvec2(pieces, 0u) : uvec2(0u);
  const uint one_by_one = cluster_class == PIECE_CUT ? pieces : 0u;
  for (uint k = 0u; k < one_by_one; ++k) {
    const uint cls = piece_class(s, first + k);
    mine += uvec2(cls == PIECE_WHOLE ? 1u : 0u, cls == PIECE_CUT ? 1u : 0u);
  }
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
    const uint cls = piece_class(s, first + k);
    if (cls == PIECE_WHOLE) drawn_pieces[list + next.x++] = first + k;
    if (cls == PIECE_CUT) drawn_pieces[list + next.y++] = first + k;
  }
}
