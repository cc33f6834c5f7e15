// GLSL only (the visibility pass's vertex shaders): the corners of the pieces a map draws, pulled
// from storage texel buffers (visibility_corners.h). The sort pass (visibility_sort.comp.glsl)
// lists per shooter the pieces each path draws; vertex v of a draw is corner v % 3 of listed
// piece v / 3 (the draw's first vertex places it in the list).
#ifndef RADBAKE_VISIBILITY_PULL_H
#define RADBAKE_VISIBILITY_PULL_H

#include "visibility_corners.h"
layout(binding = 4, r32ui) uniform readonly uimageBuffer drawn_pieces;  // [slot * piece_count + k]

vec4 pulled_corner(uint slot, uint piece_count, uint vertex) {
  const uint piece = imageLoad(drawn_pieces, int(slot * piece_count + vertex / 3u)).x;
  return corner_at(int(3u * piece + vertex % 3u));
}

#endif
