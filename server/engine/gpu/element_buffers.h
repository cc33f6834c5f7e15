// The texel elements' arrays on the GPU, shared by the passes that read or update them
// (receivers, shot_apply, the selection passes) and filled by GpuSolver.
#pragma once

#include "context.h"

namespace radbake::gpu {

// The texel elements on the GPU: a vec4 per element in every buffer but `triangle` and `area`.
struct ElementBuffers {
  Buffer position_area;  // xyz, area (m^2)
  Buffer normal_sided;   // xyz, 1 if the material is two-sided
  Buffer reflectance;    // rgb
  Buffer triangle;       // uint: the scene triangle with the texel's largest piece
  Buffer triangle_width; // float per scene triangle: its smallest altitude, for culling
  Buffer triangle_corners;  // 3 vec4 per scene triangle: its corners (xyz, relative to the scene's centre)
  Buffer triangle_neighbours;  // 3 uint per scene triangle: the triangle across each edge (gpu_shared.h TRIANGLE_*)
  Buffer triangle_two_sided;  // uint per scene triangle: 1 if its back receives (EffectPlan::back_receives)
  Buffer area;           // float, for the selection pass
  Buffer irradiance, irradiance_compensation;  // rgb H and its Kahan compensation (B = E + rho H: GpuSolver)
  Buffer unshot;                               // rgb U
};

}  // namespace radbake::gpu
