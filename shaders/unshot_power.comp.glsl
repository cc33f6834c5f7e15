#version 450
// Shooter selection, first stage: each element's unshot power (U_r + U_g + U_b) * area, and per
// span of params.span elements the largest power, the element holding it and the span's total.
// The host reduces the few spans (elements / span) and picks the batch's shooters from them.
//
// Each span is reduced as a binary tree: at stride s, element e takes e + s where e is a multiple
// of 2 s. Within a subgroup the tree runs by shuffles, with no barrier; a span longer than the
// subgroup then has its subgroups' results combined, in the same tree order, by its first
// invocation, behind one barrier. (A tree over shared memory took a barrier per level, eight for
// the longest span, and lavapipe switches every invocation at each.) The pairs are the same as a
// plain tree's, so are the sums, bit for bit.
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_shuffle_relative : require
#include "gpu_shared.h"

layout(local_size_x = UNSHOT_POWER_GROUP_SIZE) in;

// Storage texel buffers: lavapipe loads them in straight-line code, a storage buffer in a loop
// over the lanes (docs/gpu.md "Bindings and barriers").
layout(binding = 0, rgba32f) uniform readonly imageBuffer unshot;  // rgb per element
layout(binding = 1, r32f) uniform readonly imageBuffer area;
layout(std430, binding = 2) writeonly buffer SpanMax { uvec4 span_max[]; };  // (max bits, element, sum bits, 0)

layout(push_constant) uniform Push { UnshotPowerPush params; };

// Per subgroup (at most one per invocation): its part of the tree.
shared float shared_power[UNSHOT_POWER_GROUP_SIZE];
shared float shared_sum[UNSHOT_POWER_GROUP_SIZE];
shared uint shared_index[UNSHOT_POWER_GROUP_SIZE];

// One step of the tree: (power, index, sum) takes the other half's. Ties go to the lower element
// index, so the choice matches the CPU's first maximum.
void take(inout float power, inout uint index, inout float sum, float other_power, uint other_index, float other_sum) {
  if (other_power > power || (other_power == power && other_index < index)) {
    power = other_power;
    index = other_index;
  }
  sum += other_sum;
}

void main() {
  // The elements in subgroup order, so that each subgroup holds consecutive ones whatever the
  // device's mapping of invocations to subgroups (the workgroup is whole subgroups).
  const uint lane = gl_SubgroupID * gl_SubgroupSize + gl_SubgroupInvocationID;
  const uint i = gl_WorkGroupID.x * UNSHOT_POWER_GROUP_SIZE + lane;
  // Out-of-range lanes carry power -1 so they never win and add 0; no branch around the barrier.
  const bool live = i < params.element_count;
  const uint at = live ? i : 0;
  const vec4 u = imageLoad(unshot, int(at));
  const float own = (u.r + u.g + u.b) * imageLoad(area, int(at)).x;
  float power = live ? own : -1.0, sum = live ? own : 0.0;
  uint index = i;
  const uint within = min(params.span, gl_SubgroupSize);
  for (uint stride = 1; stride < within; stride <<= 1) {
    const float other_power = subgroupShuffleDown(power, stride), other_sum = subgroupShuffleDown(sum, stride);
    const uint other_index = subgroupShuffleDown(index, stride);
    if ((lane & (2 * stride - 1)) == 0) take(power, index, sum, other_power, other_index, other_sum);
  }
  if (params.span > gl_SubgroupSize) {
    if (gl_SubgroupInvocationID == 0) {
      shared_power[gl_SubgroupID] = power;
      shared_sum[gl_SubgroupID] = sum;
      shared_index[gl_SubgroupID] = index;
    }
    barrier();
    if ((lane & (params.span - 1)) == 0) {
      // This span's subgroups' results, combined pairwise at strides 1, 2, 4, ... subgroups.
      const uint first = gl_SubgroupID, parts = params.span / gl_SubgroupSize;
      for (uint stride = 1; stride < parts; stride <<= 1)
        for (uint g = first; g < first + parts; g += 2 * stride) {
          float p = shared_power[g], s = shared_sum[g];
          uint k = shared_index[g];
          take(p, k, s, shared_power[g + stride], shared_index[g + stride], shared_sum[g + stride]);
          shared_power[g] = p, shared_sum[g] = s, shared_index[g] = k;
        }
      power = shared_power[first], sum = shared_sum[first], index = shared_index[first];
    }
  }
  if ((lane & (params.span - 1)) == 0 && live)
    span_max[i / params.span] = uvec4(floatBitsToUint(power), index, floatBitsToUint(sum), 0);
}
