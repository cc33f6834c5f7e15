#version 450
// Shooter selection, first stage: each element's unshot power (U_r + U_g + U_b) * area, and per
// workgroup the largest power and the element holding it. A second dispatch (or the host, for
// few groups) reduces the groups.
#extension GL_GOOGLE_include_directive : require
#include "gpu_shared.h"

layout(local_size_x = UNSHOT_POWER_GROUP_SIZE) in;

layout(std430, binding = 0) readonly buffer Unshot { float unshot[]; };  // RGB per element
layout(std430, binding = 1) readonly buffer Area { float area[]; };
layout(std430, binding = 2) writeonly buffer GroupMax { uvec2 group_max[]; };  // (float bits, element)

layout(push_constant) uniform Push { UnshotPowerPush params; };

shared float shared_power[UNSHOT_POWER_GROUP_SIZE];
shared uint shared_index[UNSHOT_POWER_GROUP_SIZE];

void main() {
  const uint i = gl_GlobalInvocationID.x;
  const uint lane = gl_LocalInvocationID.x;
  // Out-of-range lanes carry power -1 so they never win; no branch around the barrier.
  const bool live = i < params.element_count;
  const uint at = live ? i : 0;
  const float power = live ? (unshot[3 * at] + unshot[3 * at + 1] + unshot[3 * at + 2]) * area[at] : -1.0;
  shared_power[lane] = power;
  shared_index[lane] = i;
  barrier();
  for (uint stride = UNSHOT_POWER_GROUP_SIZE / 2; stride > 0; stride >>= 1) {
    if (lane < stride) {
      const float other = shared_power[lane + stride];
      // Ties go to the lower element index, so the choice matches the CPU's first maximum.
      const bool take = other > shared_power[lane] ||
                        (other == shared_power[lane] && shared_index[lane + stride] < shared_index[lane]);
      if (take) {
        shared_power[lane] = other;
        shared_index[lane] = shared_index[lane + stride];
      }
    }
    barrier();
  }
  if (lane == 0) group_max[gl_WorkGroupID.x] = uvec2(floatBitsToUint(shared_power[0]), shared_index[0]);
}
