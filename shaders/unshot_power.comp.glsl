#version 450
// Shooter selection, first stage: each element's unshot power (U_r + U_g + U_b) * area, and per
// span of params.span elements the largest power, the element holding it and the span's total.
// The host reduces the few spans (elements / span) and picks the batch's shooters from them.
#extension GL_GOOGLE_include_directive : require
#include "gpu_shared.h"

layout(local_size_x = UNSHOT_POWER_GROUP_SIZE) in;

layout(std430, binding = 0) readonly buffer Unshot { vec4 unshot[]; };  // rgb per element
layout(std430, binding = 1) readonly buffer Area { float area[]; };
layout(std430, binding = 2) writeonly buffer SpanMax { uvec4 span_max[]; };  // (max bits, element, sum bits, 0)

layout(push_constant) uniform Push { UnshotPowerPush params; };

shared float shared_power[UNSHOT_POWER_GROUP_SIZE];
shared float shared_sum[UNSHOT_POWER_GROUP_SIZE];
shared uint shared_index[UNSHOT_POWER_GROUP_SIZE];

void main() {
  const uint i = gl_GlobalInvocationID.x;
  const uint lane = gl_LocalInvocationID.x;
  // Out-of-range lanes carry power -1 so they never win and add 0; no branch around the barrier.
  const bool live = i < params.element_count;
  const uint at = live ? i : 0;
  const float power = (unshot[at].r + unshot[at].g + unshot[at].b) * area[at];
  shared_power[lane] = live ? power : -1.0;
  shared_sum[lane] = live ? power : 0.0;
  shared_index[lane] = i;
  barrier();
  // Pairs within a span only: lane l takes lane l + stride when l is a multiple of 2 stride.
  for (uint stride = 1; stride < params.span; stride <<= 1) {
    if ((lane & (2 * stride - 1)) == 0) {
      const float other = shared_power[lane + stride];
      // Ties go to the lower element index, so the choice matches the CPU's first maximum.
      const bool take = other > shared_power[lane] ||
                        (other == shared_power[lane] && shared_index[lane + stride] < shared_index[lane]);
      if (take) {
        shared_power[lane] = other;
        shared_index[lane] = shared_index[lane + stride];
      }
      shared_sum[lane] += shared_sum[lane + stride];
    }
    barrier();
  }
  if ((lane & (params.span - 1)) == 0 && live)
    span_max[i / params.span] = uvec4(floatBitsToUint(shared_power[lane]), shared_index[lane], floatBitsToUint(shared_sum[lane]), 0);
}
