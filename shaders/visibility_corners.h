// GLSL only: the corners of the scene's pieces, binding 3 of the visibility pass's sets (the
// draws' vertex pulling, the sort, both compute rasterisers), declared once. Per corner, xyz: its
// position (from the scene bounds' centre); w: the piece's scene triangle, as uint bits. A storage
// texel buffer (straight-line loads on lavapipe, not a loop over the lanes: docs/gpu.md
// "Bindings and barriers"), read as uints: a float texel's load may flush the denormal bit
// patterns that small triangle numbers make.
#ifndef RADBAKE_VISIBILITY_CORNERS_H
#define RADBAKE_VISIBILITY_CORNERS_H

layout(binding = 3, rgba32ui) uniform readonly uimageBuffer corners;

vec4 corner_at(int k) { return uintBitsToFloat(imageLoad(corners, k)); }

#endif
