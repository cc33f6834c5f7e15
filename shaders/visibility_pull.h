// GLSL only (the visibility pass's vertex shaders): the corners of the pieces a map draws, pulled
// from storage buffers. The sort pass (visibility_sort.comp.glsl) lists per shooter the pieces
// each path draws; vertex v of a draw is corner v % 3 of listed piece v / 3 (the draw's first
// vertex places it in the list).
#ifndef RADBAKE_VISIBILITY_PULL_H
#define RADBAKE_VISIBILITY_PULL_H

// xyz: world-space corner (from the scene bounds' centre); w: the scene triangle, as uint bits.
layout(std430, binding = 3) readonly buffer Corners { vec4 corners[]; };
layout(std430, binding = 4) readonly buffer DrawnPieces { uint drawn_pieces[]; };  // [slot * piece_count + k]

vec4 pulled_corner(uint slot, uint piece_count, uint vertex) {
  const uint piece = drawn_pieces[slot * piece_count + vertex / 3u];
  return corners[3u * piece + vertex % 3u];
}

#endif
