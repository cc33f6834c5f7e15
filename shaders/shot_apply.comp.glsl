#version 450
// The batch's light added to every receiver: dH_j = sum over shooters of power * scale * f_ij
// (receivers.comp.glsl computed f, shot_scale.comp.glsl the scale), then H_j += dH and
// U_j += rho_j dH. H is kept with Kahan compensation, so a million small additions do not drift
// in float. The radiosity is not kept here: it is B_j = E_j + rho_j H_j at every step, and the
// host computes it from H when it reads the state (GpuSolver's radiosity()); accumulating it as
// well cost this pass 13% (docs/performance.md, 2026-12-24). Each subgroup also sums the power
// it delivered, for the energy balance.
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#include "gpu_shared.h"

layout(local_size_x = SHOT_APPLY_GROUP_SIZE) in;

#include "shooters.h"
layout(std140, binding = 1) uniform ShotScales { vec4 shot_scale[GPU_MAX_BATCH]; };
layout(std430, binding = 2) readonly buffer ShotFactor { float shot_factor[]; };  // [slot * element_count + j]
layout(std430, binding = 3) readonly buffer PositionArea { vec4 position_area[]; };  // xyz, area
layout(std430, binding = 4) readonly buffer Reflectance { vec4 reflectance[]; };     // rgb
layout(std430, binding = 5) buffer Irradiance { vec4 irradiance[]; };                 // rgb: H, a: unused
layout(std430, binding = 6) buffer IrradianceCompensation { vec4 irradiance_compensation[]; };
layout(std430, binding = 7) buffer Unshot { vec4 unshot[]; };
layout(std430, binding = 8) writeonly buffer GroupDelivered { float group_delivered[]; };  // W per subgroup
layout(std430, binding = 9) readonly buffer ReceiverIndex { uint receiver_index[]; };    // the elements that can receive, ascending
layout(std430, binding = 10) readonly buffer ReceiverSlots { uint receiver_slots[]; };    // [j]: the slots whose factor was written

layout(push_constant) uniform Push { ShotApplyPush params; };

// The batch's irradiance at receiver element j: the sum over the shooters it can receive
// from (receiver_slots, written by receivers.comp.glsl; the other factors are zero and may be
// stale). Like the receivers pass, the loop runs over the subgroup's shooters only: a SIMD
// device pays for a shooter any lane of the subgroup needs. Grey scenes (effects.colour): the red channel's
// sum is every channel's.
vec3 batch_irradiance(uint j, bool live) {
  const uint mine = live ? receiver_slots[j] : 0u;
  vec3 dh = vec3(0.0);
  for (uint todo = subgroupOr(mine); todo != 0u; todo &= todo - 1u) {
    const uint slot = findLSB(todo);
    if (((mine >> slot) & 1u) == 0u) continue;
    const float f = shot_scale[slot].x * shot_factor[slot * params.element_count + j];
    if (params.grey != 0u)
      dh.r += shooters[slot].power.r * f;
    else
      dh += shooters[slot].power.rgb * f;
  }
  return params.grey != 0u ? vec3(dh.r) : dh;
}

void main() {
  const uint k = gl_GlobalInvocationID.x;
  float delivered = 0.0;
  const bool live = k < params.receiver_count;
  const uint j = live ? receiver_index[k] : 0u;
  const vec3 dh = batch_irradiance(j, live);
  if (live && dh != vec3(0.0)) {
    const vec3 rho = reflectance[j].rgb;
    // Kahan: the compensation holds what the last addition lost (precise: no reassociation).
    precise vec3 y = dh - irradiance_compensation[j].rgb;
    precise vec3 t = irradiance[j].rgb + y;
    irradiance_compensation[j].rgb = (t - irradiance[j].rgb) - y;
    irradiance[j].rgb = t;
    if (params.reflect_onward != 0u) unshot[j].rgb += rho * dh;
    delivered = (dh.r + dh.g + dh.b) * position_area[j].w;
  }
  // Within each subgroup by subgroupAdd; the host adds the subgroups' sums. Not across the
  // workgroup through shared memory: that needs a barrier, at which lavapipe switches every
  // invocation (docs/performance.md, 2026-12-25). shot_apply.cpp sizes the buffer by
  // Context::subgroups_per_workgroup, this gl_NumSubgroups.
  const float subgroup_delivered = subgroupAdd(delivered);
  if (subgroupElect()) group_delivered[gl_WorkGroupID.x * gl_NumSubgroups + gl_SubgroupID] = subgroup_delivered;
}
