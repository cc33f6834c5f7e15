// GLSL only (the visibility pass's vertex shaders): the corners of the pieces a map draws, pulled
// from storage texel buffers (one gather on lavapipe, not a load per lane). The sort pass (visibility_sort.comp.glsl) lists per shooter the pieces
// each path draws; vertex v of a draw is corner v % 3 of listed piece v / 3 (the draw's first
// vertex places it in the list).
#ifndef RADBAKE_VISIBILITY_PULL_H
#define RADBAKE_VISIBILITY_PULL_H

// xyz: world-space corner (from the scene bounds' centre); w: the scene triangle, as uint bits.
layout(binding = 3, rgba32ui) uniform readonly uimageBuffer corners;
layout(binding = 4, r32ui) uniform readonly uimageBuffer drawn_pieces;  // [slot * piece_count + k]
// Corner k, its triangle's bits in w exactly: read as uints, since a float texel's load may
// flush the small integers' denormal bit patterns.
vec4 corner_at(int k) { return uintBitsToFloat(imageLoad(corners, k)); }

vec4 pulled_corner(uint slot, uint piece_count, uint vertex) {
  const uint piece = imageLoad(drawn_pieces, int(slot * piece_count + vertex / 3u)).x;
  return corner_at(int(3u * piece + vertex % 3u));
}

#endif
