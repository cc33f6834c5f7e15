// GLSL only: what the visibility pass's two compute rasterisers (visibility_raster.comp.glsl,
// the small pieces; visibility_cast.comp.glsl, the cut ones) read and write, declared once.
#ifndef RADBAKE_VISIBILITY_COMPUTE_MAPS_H
#define RADBAKE_VISIBILITY_COMPUTE_MAPS_H

layout(std430, binding = 1) buffer VisibleMask { uint visible_mask[]; };
// Storage texel buffers where only read: straight-line loads on lavapipe, not a loop over the
// lanes.
layout(binding = 2, rgba32f) uniform readonly imageBuffer planes;  // unit normal n, n . p
#include "visibility_corners.h"
// The sort's: [PIECE_CLASS_WORDS (slot, cluster) + c], bit k: piece first + k; c = 0 small, 3 cast
layout(std430, binding = 9) readonly buffer PieceClasses { uvec2 piece_classes[]; };
// The maps, [slot * resolution^2 + y * resolution + x]: depth bits << 32 | triangle; all ones
// where empty. The draws' fragment stage writes the same buffer alike (visibility.frag.glsl).
layout(std430, binding = 10) buffer IdMaps { uint64_t id_maps[]; };

layout(push_constant) uniform Push { VisibilitySortPush params; };

#endif
