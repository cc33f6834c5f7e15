#version 450
// Receivers: one invocation per texel element computes what each of the batch's shooters would
// send it, per unit of the shooter's power. For an element shooter i (w_i = 1/2 per face of a
// two-sided shooter) receiver j's factor is
//     f_ij = w_i * sum over sub-disks s of a cos(t_j) cos(t_i) / (pi r^2 + a),  a = A_i / m^2
// if j is visible in i's stereographic map; for a light, Lambert's law: cos(t_j) / r^2 (spot:
// times the cone falloff), or cos(t_j) for a directional light. The factors go to shot_factor
// (slot-major) and each workgroup's sum of f_ij A_j per slot to group_gathered; shot_scale.comp
// then decides how much of each shot may arrive and shot_apply.comp adds it. The same formulas
// as the CPU reference (server/engine/reference_solver.cpp), in float.
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#include "gpu_shared.h"

layout(local_size_x = RECEIVER_GROUP_SIZE) in;

layout(std430, binding = 0) readonly buffer Shooters { Shooter shooters[]; };
layout(std430, binding = 1) readonly buffer PositionArea { vec4 position_area[]; };      // xyz, area
layout(std430, binding = 2) readonly buffer NormalSided { vec4 normal_sided[]; };        // xyz, 1 if two-sided
layout(std430, binding = 3) readonly buffer Triangle { uint element_triangle[]; };
layout(std430, binding = 4) readonly buffer VisibleMask { uint visible_mask[]; };
layout(binding = 5) uniform usampler2DArray id_maps;
layout(std430, binding = 6) readonly buffer Planes { vec4 planes[]; };  // per scene triangle
layout(std430, binding = 7) readonly buffer TriangleWidth { float triangle_width[]; };  // smallest altitude, m
layout(std430, binding = 8) writeonly buffer ShotFactor { float shot_factor[]; };  // [slot * element_count + j]
layout(std430, binding = 9) writeonly buffer GroupGathered { float group_gathered[]; };  // [group * GPU_MAX_BATCH + slot]
layout(std430, binding = 10) readonly buffer ReceiverIndex { uint receiver_index[]; };  // the elements that can receive

layout(push_constant) uniform Push { ReceiverPush params; };

#include "stereographic.h"

// Per slot, one partial sum per subgroup (at most one subgroup per invocation).
shared float shared_gathered[GPU_MAX_BATCH][RECEIVER_GROUP_SIZE];

const float kPi = 3.14159265358979;

// Which face of the receiver sees direction `to_shooter`: +1 front, -1 back (two-sided only), 0 none.
float facing(vec3 normal, bool two_sided, vec3 to_shooter) {
  const float c = dot(normal, to_shooter);
  return c > 0.0 ? 1.0 : (c < 0.0 && two_sided ? -1.0 : 0.0);
}

// Is receiver j, at `point` on `triangle`, visible in shooter `slot`'s map? The receiver looks
// itself up: if the pixel shows its own triangle it is visible; otherwise the pixel shows some
// other triangle T, and the receiver is hidden when T's plane crosses the receiver's own ray in
// front of it. Testing against T's plane along the receiver's exact ray, rather than against a
// depth sampled at the pixel centre, needs no slope bias: a coplanar neighbouring triangle
// meets the ray at the receiver itself, so a wall cut into many triangles shows no seams, while
// an occluder even 0.1 mm in front still shadows. Only the pixel's choice of T is quantised.
bool visible(const Shooter s, uint slot, vec3 point, uint triangle) {
  const vec3 local = to_shooter_frame(s, point);
  const float res = float(params.map_resolution);
  vec2 map_xy;
  float depth;
  vec3 ray_origin, ray_direction;
  if (s.info.x == SHOOTER_DIRECTIONAL) {
    map_xy = local.xy / s.axis_x.w;
    depth = -local.z;
    ray_direction = -s.axis_z.xyz;
    ray_origin = point - ray_direction * depth;
  } else {
    depth = length(local);
    const vec3 d = local / max(depth, 1e-30);
    map_xy = direction_to_map(d);
    // The map's rim (d.z = 0) is where triangles are clipped, and the clipped edges are chords
    // of the unit circle, so the outermost pixels may show nothing although a wall is there.
    // Look up from at least 1.5 pixels inside the rim: the plane test below is against the
    // receiver's own ray, so the neighbouring pixel's triangle decides as well.
    map_xy *= min(1.0, (1.0 - 3.0 / res) / max(length(map_xy), 1e-30));
    ray_origin = shooter_eye(s);
    ray_direction = (point - ray_origin) / max(depth, 1e-30);
  }
  const ivec2 pixel = clamp(ivec2((map_xy * 0.5 + 0.5) * res), ivec2(0), ivec2(params.map_resolution - 1));
  const uint stored_id = texelFetch(id_maps, ivec3(pixel, slot), 0).r;
  if (stored_id == triangle || stored_id == 0xffffffffu) return true;
  const vec4 plane = planes[stored_id];
  const float tolerance = depth * params.depth_bias + params.receiver_offset;
  // T hides the receiver only if its plane crosses the ray between eye and receiver: a crossing
  // behind the eye (t <= 0) hides nothing, and neither does a T seen edge-on, whose plane holds
  // the ray (falling back to a depth sampled at the pixel centre there lost 0.4% of a closed
  // box's light at coarse map resolutions).
  if (abs(dot(plane.xyz, ray_direction)) < 1e-4) return true;
  const float crossing = plane_distance(plane, ray_origin, ray_direction);
  return !(crossing > 0.0 && crossing + tolerance < depth);
}

// Within the band where visible() moves its lookup inside the rim. A triangle whose edge lies in
// the hemisphere's plane (a wall cut at the light's height) is clipped to nothing, so the map
// never shows it, yet its receivers on that edge count as inside (info.z): the mask cannot say
// they are hidden. (Culling them lost a light's brightest row of texels in a closed box; the
// closed shot then scaled the rest up by 19%.)
bool near_rim(const Shooter s, vec3 point) {
  if (s.info.x == SHOOTER_DIRECTIONAL) return false;
  const vec3 local = to_shooter_frame(s, point);
  return length(direction_to_map(local / max(length(local), 1e-30))) > 1.0 - 3.0 / float(params.map_resolution);
}

// Irradiance per unit U (element) or intensity (light) at receiver j from shooter `slot`.
float gather(uint slot, uint j, vec3 pj, vec3 nj, bool two_sided_j, uint triangle) {
  const Shooter s = shooters[slot];
  // Culling: skip texels of triangles the map did not show, but only triangles wide enough
  // (smallest altitude over distance, against four pixels at the map's centre) that showing
  // nothing means hidden; a sub-pixel triangle may fall between pixel centres.
  const float reach = length(pj - shooter_eye(s));
  const bool mask_says_hidden = params.test_visibility != 0u && ((visible_mask[triangle] >> slot) & 1u) == 0u && !near_rim(s, pj);
  if (mask_says_hidden && triangle_width[triangle] > reach * 16.0 / float(params.map_resolution)) return 0.0;
  const uint type = s.info.x;
  float factor = 0.0;
  vec3 facing_normal = nj;
  if (type == SHOOTER_ELEMENT) {
    const vec3 ci = s.origin.xyz, ni = s.axis_z.xyz;
    const vec3 to_shooter = ci - pj;
    const float side_j = facing(nj, two_sided_j, to_shooter);
    const bool in_front = dot(ni, to_shooter) < 0.0 && side_j != 0.0 && j != s.info.y;
    if (!in_front) return 0.0;
    facing_normal = nj * side_j;
    const float area_i = s.axis_z.w, side_x = s.spot_extra.y, side_y = s.spot_extra.z;
    // Near field (within two shooter widths): the disk approximation saturates; split finer, and
    // for a patch finer still, so no sub-disk is wider than half the receiver's distance to the
    // nearest point of the shooter's rectangle.
    const float r2_centre = dot(to_shooter, to_shooter);
    const uint near = r2_centre < 4.0 * area_i ? max(params.subdisks, params.near_subdisks) : params.subdisks;
    const vec3 rel = pj - ci;
    const vec2 outside = max(abs(vec2(dot(rel, s.axis_x.xyz), dot(rel, s.axis_y.xyz))) - 0.5 * vec2(side_x, side_y), vec2(0.0));
    const float r_near = sqrt(dot(outside, outside) + dot(rel, ni) * dot(rel, ni));
    const float wanted = 2.0 * max(side_x, side_y) / max(r_near, 1e-30);
    const uint m = max(near, uint(min(ceil(wanted), float(MAX_SUBDISKS))));
    const float sub_area = area_i / float(m * m);
    for (uint a = 0; a < m; ++a)
      for (uint c = 0; c < m; ++c) {
        const vec3 sp = ci + s.axis_x.xyz * (((float(a) + 0.5) / float(m) - 0.5) * side_x) +
                        s.axis_y.xyz * (((float(c) + 0.5) / float(m) - 0.5) * side_y);
        const vec3 d = sp - pj;
        const float r2 = dot(d, d), inv_r = inversesqrt(r2);
        const float cos_j = max(dot(facing_normal, d) * inv_r, 0.0), cos_i = max(-dot(ni, d) * inv_r, 0.0);
        factor += sub_area * cos_j * cos_i / (kPi * r2 + sub_area);
      }
    factor *= s.axis_y.w;
  } else {
    vec3 to_light;
    float scale = 1.0;
    if (type == SHOOTER_DIRECTIONAL) {
      to_light = s.axis_z.xyz;
    } else {
      const vec3 rel = s.origin.xyz - pj;
      const float r2 = dot(rel, rel);
      to_light = rel * inversesqrt(r2);
      scale = 1.0 / r2;
      // This shooter is one hemisphere of the light: the receiver must lie in it.
      const float dz = -dot(to_light, s.axis_z.xyz);
      if (dz < 0.0 || (dz == 0.0 && s.info.z == 0u)) return 0.0;
      if (type == SHOOTER_SPOT) scale *= spot_falloff(s, -to_light);
    }
    const float side_j = facing(nj, two_sided_j, to_light);
    if (side_j == 0.0 || scale <= 0.0) return 0.0;
    facing_normal = nj * side_j;
    factor = scale * dot(facing_normal, to_light);
  }
  if (!(factor > 0.0)) return 0.0;
  if (params.test_visibility != 0u && !visible(s, slot, pj, triangle)) return 0.0;
  return factor;
}

void main() {
  // The effect plan may leave out elements no source can reach (docs/effects.md): their factors
  // stay zero and are never read.
  const uint k = gl_GlobalInvocationID.x;
  const uint lane = gl_LocalInvocationID.x;
  const bool live = k < params.receiver_count;
  const uint j = live ? receiver_index[k] : 0u;
  const vec4 pa = live ? position_area[j] : vec4(0.0);
  const vec4 ns = live ? normal_sided[j] : vec4(0.0, 0.0, 1.0, 0.0);
  const uint triangle = live ? element_triangle[j] : 0u;
  // The workgroup's sum of f A per slot: within each subgroup by subgroupAdd, then across the
  // subgroups through shared memory, behind one barrier (a tree over shared memory took six,
  // and each barrier costs llvmpipe a switch of every invocation).
  for (uint slot = 0; slot < params.shooter_count; ++slot) {
    const float f = live ? gather(slot, j, pa.xyz, ns.xyz, ns.w != 0.0, triangle) : 0.0;
    if (live) shot_factor[slot * params.element_count + j] = f;
    const float subgroup_sum = subgroupAdd(f * pa.w);
    if (subgroupElect()) shared_gathered[slot][gl_SubgroupID] = subgroup_sum;
  }
  barrier();
  if (lane < params.shooter_count) {
    float sum = 0.0;
    for (uint s = 0; s < gl_NumSubgroups; ++s) sum += shared_gathered[lane][s];
    group_gathered[gl_WorkGroupID.x * GPU_MAX_BATCH + lane] = sum;
  }
}
