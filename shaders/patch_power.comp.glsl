#version 450
// Shooter selection over patches (solver.patch_size > 1): each patch's unshot power, the sum of
// (U_r + U_g + U_b) * area over its member texels, written as the first channel of a vec4 so
// the element selection pass (unshot_power) ranks patches exactly as it ranks texels.
#extension GL_GOOGLE_include_directive : require
#include "gpu_shared.h"

layout(local_size_x = PATCH_POWER_GROUP_SIZE) in;

layout(std430, binding = 0) readonly buffer Unshot { vec4 unshot[]; };
layout(std430, binding = 1) readonly buffer Area { float area[]; };
layout(std430, binding = 2) readonly buffer PatchFirst { uint patch_first[]; };  // patch_count + 1 offsets
layout(std430, binding = 3) readonly buffer PatchMembers { uint patch_members[]; };
layout(std430, binding = 4) writeonly buffer PatchPower { vec4 patch_power[]; };

layout(push_constant) uniform Push { PatchPowerPush params; };

void main() {
  const uint p = gl_GlobalInvocationID.x;
  if (p >= params.patch_count) return;
  float power = 0.0;
  for (uint k = patch_first[p]; k < patch_first[p + 1]; ++k) {
    const uint i = patch_members[k];
    power += (unshot[i].r + unshot[i].g + unshot[i].b) * area[i];
  }
  patch_power[p] = vec4(power, 0.0, 0.0, 0.0);
}
