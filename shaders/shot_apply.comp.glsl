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
// Per-element data as storage texel buffers, as in receivers.comp.glsl: lavapipe loads them in
// straight-line code instead of a loop over the lanes (docs/performance.md "Storage texel
// buffers").
layout(binding = 2, r32f) uniform readonly imageBuffer shot_factor;  // [slot * element_count + j]
layout(binding = 3, rgba32f) uniform readonly imageBuffer position_area;  // xyz, area
layout(binding = 4, rgba32f) uniform readonly imageBuffer reflectance;    // rgb
layout(binding = 5, rgba32f) uniform imageBuffer irradiance;              // rgb: H, a: unused
layout(binding = 6, rgba32f) uniform imageBuffer irradiance_compensation;
layout(binding = 7, rgba32f) uniform imageBuffer unshot;
layout(std430, binding = 8) writeonly buffer GroupDelivered { float group_delivered[]; };  // W per subgroup
layout(binding = 9, r32ui) uniform readonly uimageBuffer receiver_index;  // the elements that can receive, ascending
layout(binding = 10, r32ui) uniform readonly uimageBuffer receiver_slots;  // [j]: the slots whose factor was written

layout(push_constant) uniform Push { ShotApplyPush params; };

// The batch's irradiance at receiver element j: the sum over the shooters it can receive
// from (receiver_slots, written by receivers.comp.glsl; the other factors are zero and may be
// stale). Like the receivers pass, the loop runs over the subgroup's shooters only: a SIMD
// device pays for a shooter any lane of the subgroup needs. Grey scenes (effects.colour): the red channel's
// sum is every channel's.
vec3 batch_irradiance(uint j, bool live) {
  const uint mine = live ? imageLoad(receiver_slots, int(j)).x : 0u;
  vec3 dh = vec3(0.0);
  for (uint todo = subgroupOr(mine); todo != 0u; todo &= todo - 1u) {
    const uint slot = findLSB(todo);
    if (((mine >> slot) & 1u) == 0u) continue;
    const float f = shot_scale[slot].x * imageLoad(shot_factor, int(slot * params.element_count + j)).x;
    if (params.grey != 0u)
      dh.r += shooter_power(slot).r * f;
    else
      dh += shooter_power(slot).rgb * f;
  }
  return params.grey != 0u ? vec3(dh.r) : dh;
}

void main() {
  const uint k = gl_GlobalInvocationID.x;
  float delivered = 0.0;
  const bool live = k < params.receiver_count;
  const uint j = live ? imageLoad(receiver_index, int(k)).x : 0u;
  const vec3 dh = batch_irradiance(j, live);
  if (live && dh != vec3(0.0)) {
    const vec3 rho = imageLoad(reflectance, int(j)).rgb;
    // Kahan: the compensation holds what the last addition lost (precise: no reassociation).
    const vec4 h = imageLoad(irradiance, int(j)), lost = imageLoad(irradiance_compensation, int(j));
    precise vec3 y = dh - lost.rgb;
    precise vec3 t = h.rgb + y;
    precise vec3 lost_now = (t - h.rgb) - y;
    imageStore(irradiance_compensation, int(j), vec4(lost_now, lost.a));
    imageStore(irradiance, int(j), vec4(t, h.a));
    if (params.reflect_onward != 0u) {
      const vec4 u = imageLoad(unshot, int(j));
      imageStore(unshot, int(j), vec4(u.rgb + rho * dh, u.a));
    }
    delivered = (dh.r + dh.g + dh.b) * imageLoad(position_area, int(j)).w;
  }
  // Within each subgroup by subgroupAdd; the host adds the subgroups' sums. Not across the
  // workgroup through shared memory: that needs a barrier, at which lavapipe switches every
  // invocation (docs/performance.md, 2026-12-25). shot_apply.cpp sizes the buffer by
  // Context::subgroups_per_workgroup, this gl_NumSubgroups.
  const float subgroup_delivered = subgroupAdd(delivered);
  if (subgroupElect()) group_delivered[gl_WorkGroupID.x * gl_NumSubgroups + gl_SubgroupID] = subgroup_delivered;
}
