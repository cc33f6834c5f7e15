#version 450
// Shooter selection over patches (solver.patch_size > 1): each patch's unshot power, the sum of
// (U_r + U_g + U_b) * area over its member texels, written as the first channel of a vec4 so
// the element selection pass (unshot_power) ranks patches exactly as it ranks texels.
#extension GL_GOOGLE_include_directive : require
#include "gpu_shared.h"

layout(local_size_x = PATCH_POWER_GROUP_SIZE) in;

// Storage texel buffers: lavapipe loads them in straight-line code, a storage buffer in a loop
// over the lanes (docs/gpu.md "Bindings and barriers").
layout(binding = 0, rgba32f) uniform readonly imageBuffer unshot;
layout(binding = 1, r32f) uniform readonly imageBuffer area;
layout(binding = 2, r32ui) uniform readonly uimageBuffer patch_first;  // patch_count + 1 offsets
layout(binding = 3, r32ui) uniform readonly uimageBuffer patch_members;
layout(binding = 4, rgba32f) uniform writeonly imageBuffer patch_power;

layout(push_constant) uniform Push { PatchPowerPush params; };

void main() {
  const uint p = gl_GlobalInvocationID.x;
  if (p >= params.patch_count) return;
  float power = 0.0;
  const uint end = imageLoad(patch_first, int(p + 1u)).x;
  for (uint k = imageLoad(patch_first, int(p)).x; k < end; ++k) {
    const int i = int(imageLoad(patch_members, int(k)).x);
    const vec4 u = imageLoad(unshot, i);
    power += (u.r + u.g + u.b) * imageLoad(area, i).x;
  }
  imageStore(patch_power, int(p), vec4(power, 0.0, 0.0, 0.0));
}
