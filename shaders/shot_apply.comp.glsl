#version 450
// The batch's light added to every receiver: dH_j = sum over shooters of power * scale * f_ij
// (receivers.comp.glsl computed f, shot_scale.comp.glsl the scale), then H_j += dH,
// B_j += rho_j dH, U_j += rho_j dH. H and B are kept with Kahan compensation, so a million small
// additions do not drift in float. Each workgroup also sums the power it delivered, for the
// energy balance.
#extension GL_GOOGLE_include_directive : require
#include "gpu_shared.h"

layout(local_size_x = SHOT_APPLY_GROUP_SIZE) in;

layout(std430, binding = 0) readonly buffer Shooters { Shooter shooters[]; };
layout(std430, binding = 1) readonly buffer ShotScales { vec4 shot_scale[]; };
layout(std430, binding = 2) readonly buffer ShotFactor { float shot_factor[]; };  // [slot * element_count + j]
layout(std430, binding = 3) readonly buffer PositionArea { vec4 position_area[]; };  // xyz, area
layout(std430, binding = 4) readonly buffer Reflectance { vec4 reflectance[]; };     // rgb
layout(std430, binding = 5) buffer Irradiance { vec4 irradiance[]; };                 // rgb: H, a: unused
layout(std430, binding = 6) buffer IrradianceCompensation { vec4 irradiance_compensation[]; };
layout(std430, binding = 7) buffer Radiosity { vec4 radiosity[]; };
layout(std430, binding = 8) buffer RadiosityCompensation { vec4 radiosity_compensation[]; };
layout(std430, binding = 9) buffer Unshot { vec4 unshot[]; };
layout(std430, binding = 10) writeonly buffer GroupDelivered { float group_delivered[]; };  // W per workgroup
layout(std430, binding = 11) readonly buffer ReceiverIndex { uint receiver_index[]; };    // the elements that can receive

layout(push_constant) uniform Push { ShotApplyPush params; };

shared float shared_delivered[SHOT_APPLY_GROUP_SIZE];

// Grey scenes (effects.colour): the red channel's sum is every channel's.
vec3 batch_irradiance(uint j) {
  if (params.grey != 0u) {
    float dh = 0.0;
    for (uint slot = 0; slot < params.shooter_count; ++slot)
      dh += shooters[slot].power.r * (shot_scale[slot].x * shot_factor[slot * params.element_count + j]);
    return vec3(dh);
  }
  vec3 dh = vec3(0.0);
  for (uint slot = 0; slot < params.shooter_count; ++slot)
    dh += shooters[slot].power.rgb * (shot_scale[slot].x * shot_factor[slot * params.element_count + j]);
  return dh;
}

void main() {
  const uint k = gl_GlobalInvocationID.x;
  const uint lane = gl_LocalInvocationID.x;
  float delivered = 0.0;
  if (k < params.receiver_count) {
    const uint j = receiver_index[k];
    const vec3 dh = batch_irradiance(j);
    if (dh != vec3(0.0)) {
      const vec3 rho = reflectance[j].rgb;
      // Kahan: the compensation holds what the last addition lost (precise: no reassociation).
      precise vec3 y = dh - irradiance_compensation[j].rgb;
      precise vec3 t = irradiance[j].rgb + y;
      irradiance_compensation[j].rgb = (t - irradiance[j].rgb) - y;
      irradiance[j].rgb = t;
      precise vec3 yb = rho * dh - radiosity_compensation[j].rgb;
      precise vec3 tb = radiosity[j].rgb + yb;
      radiosity_compensation[j].rgb = (tb - radiosity[j].rgb) - yb;
      radiosity[j].rgb = tb;
      if (params.reflect_onward != 0u) unshot[j].rgb += rho * dh;
      delivered = (dh.r + dh.g + dh.b) * position_area[j].w;
    }
  }
  shared_delivered[lane] = delivered;
  barrier();
  for (uint stride = SHOT_APPLY_GROUP_SIZE / 2; stride > 0; stride >>= 1) {
    if (lane < stride) shared_delivered[lane] += shared_delivered[lane + stride];
    barrier();
  }
  if (lane == 0) group_delivered[gl_WorkGroupID.x] = shared_delivered[0];
}
