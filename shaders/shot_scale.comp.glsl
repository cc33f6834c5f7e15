#version 450
// Conservation: how much of each shot may arrive. One workgroup per shooter of the batch.
//
// The receivers point-sample the form factor at texel centres, and next to a shooter (a floor
// texel in a corner, a lamp under a ceiling) the sampled sum over receivers misses what the
// shooter sends: a closed box gathered up to 1.025 of some shots and as little as 0.90 of
// others, so highly reflective scenes gained or lost light with every bounce. So:
//   - no shot delivers more than the shooter sends through its hemisphere: the factors are
//     scaled down to that where they exceed it;
//   - a shot whose visibility map is closed (receiving faces all round) delivers exactly that:
//     the factors are scaled up or down to it, as a hemicube's pixels always add up to one.
// Closed means that the pixels with no receiving face in their 3 x 3 neighbourhood (nothing, or
// the back of a single-sided face, which absorbs what reaches it), leaving out the
// disk's outer two pixels, weigh at most kOpenTolerance (1%) of the hemisphere by the receivers'
// kernel (cos theta / pi for elements, solid angle for lights). A wall meeting the shooter's
// plane 3 cm away leaves slivers of nothing at the horizon, where the rasteriser's straight
// chords fall short of the wall's bent bottom edge (the edge passes the eye so closely that its
// equal segments span ~70 degrees): a texel next to a box's edge counted 0.2% of its hemisphere
// open and lost 5% per shot, a corner texel 0.6%. A real hole that small keeps the light that
// should have escaped through it: at most 1% of that shot. An open map is not scaled up: what
// it misses may have escaped, and a sub-pixel receiver may show in no pixel at all.
// Directional lights (no near field, no hemisphere) keep scale 1.
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#include "gpu_shared.h"

layout(local_size_x = SHOT_SCALE_GROUP_SIZE) in;

#include "shooters.h"
// Read as storage texel buffers, as in receivers.comp.glsl (docs/performance.md "Storage texel
// buffers").
layout(binding = 1, r32f) uniform readonly imageBuffer group_gathered;  // [slot * group_count + row]
// The visibility maps, as receivers.comp.glsl reads them: x the triangle, all ones where empty.
layout(binding = 2, rg32ui) uniform readonly uimageBuffer id_maps;
layout(std430, binding = 3) writeonly buffer ShotScales { vec4 shot_scale[]; };  // one per slot (gpu_shared.h)
layout(binding = 4, rgba32f) uniform readonly imageBuffer planes;  // per scene triangle: unit normal, n . p
layout(binding = 5, r32ui) uniform readonly uimageBuffer triangle_two_sided;

layout(push_constant) uniform Push { ShotScalePush params; };

#include "stereographic.h"

// Per subgroup (at most one per invocation): the partial sums, added up behind one barrier.
shared vec3 shared_sums[SHOT_SCALE_GROUP_SIZE];
// workgroup_sum()'s partial sums and total.
shared float shared_partial[SHOT_SCALE_GROUP_SIZE];
shared float shared_total;

const float kOpenTolerance = 1e-2;
const uint kPhases = 16u;  // the open test reads a map's rows in this many interleaved parts

// Does the pixel show a face that receives light from the eye: a double-sided one, or the front
// of a single-sided one? (The back of a single-sided face blocks light and absorbs it, so light
// sent there is lost, not redistributed: a floor texel under a box sees only the box's backs.)
bool shows_receiver(ivec2 pixel, uint slot, vec3 eye) {
  const uint res = params.map_resolution;
  const uint id = imageLoad(id_maps, int((slot * res + uint(pixel.y)) * res + uint(pixel.x))).x;
  if (id == 0xffffffffu) return false;
  if (imageLoad(triangle_two_sided, int(id)).x != 0u) return true;
  const vec4 plane = imageLoad(planes, int(id));
  return dot(plane.xyz, eye) > plane.w;
}

bool near_receiver(ivec2 pixel, uint slot, int last, vec3 eye) {
  if (shows_receiver(pixel, slot, eye)) return true;
  for (int dy = -1; dy <= 1; ++dy)
    for (int dx = -1; dx <= 1; ++dx)
      if ((dx != 0 || dy != 0) && shows_receiver(clamp(pixel + ivec2(dx, dy), ivec2(0), ivec2(last)), slot, eye)) return true;
  return false;
}

// The pixel of sample (sx, sy): the centre of its step x step block.
ivec2 sample_pixel(uint sx, uint sy, uint step) { return ivec2(sx, sy) * int(step) + int(step / 2u); }

// The squared map radius of a pixel's centre.
float pixel_q(ivec2 pixel, uint res) {
  const vec2 xy = pixel_centre(vec2(pixel), float(res));
  return dot(xy, xy);
}

// A sample's weight by the receivers' kernel, per unit of map area: solid angle 4 / (1 + q)^2,
// times cos(theta) = (1 - q) / (1 + q) for an element.
float sample_weight(float q, uint type) {
  const float solid = 1.0 / ((1.0 + q) * (1.0 + q));
  return type == SHOOTER_ELEMENT ? solid * (1.0 - q) / (1.0 + q) : solid;
}

// The workgroup's sum of v, the same in every invocation (every invocation must call it):
// within each subgroup by subgroupAdd, then across the subgroups by invocation 0, in the order
// main() adds its own sums.
float workgroup_sum(float v) {
  const float subgroup_sum = subgroupAdd(v);
  if (subgroupElect()) shared_partial[gl_SubgroupID] = subgroup_sum;
  barrier();
  if (gl_LocalInvocationID.x == 0u) {
    float sum = 0.0;
    for (uint g = 0; g < gl_NumSubgroups; ++g) sum += shared_partial[g];
    shared_total = sum;
  }
  barrier();
  return shared_total;
}

// Adds slot's partial sum g (if there is one) to gathered, with Kahan compensation.
void add_partial(uint slot, uint g, inout float gathered, inout float lost) {
  if (g >= params.group_count) return;
  precise float y = imageLoad(group_gathered, int(slot * params.group_count + g)).x - lost;
  precise float t = gathered + y;
  lost = (t - gathered) - y;
  gathered = t;
}

void main() {
  const uint slot = gl_WorkGroupID.x;
  const uint lane = gl_LocalInvocationID.x;
  const Shooter s = shooter_at(slot);
  const uint type = s.info.x;

  // The receivers' partial sums, with Kahan compensation: a million texels make 62k of them
  // (one per subgroup of eight on lavapipe). Four of the lane's per iteration, written out, in
  // the order one per iteration would add them: lavapipe ends an invocation's loops after 65535
  // iterations in all (docs/gpu.md "Cut pieces"), and a 16384^2 atlas makes 16.8M per slot, 65.5k
  // for each of 256 lanes one at a time.
  float gathered = 0.0, lost = 0.0;
  for (uint g = lane; g < params.group_count; g += 4u * SHOT_SCALE_GROUP_SIZE) {
    add_partial(slot, g, gathered, lost);
    add_partial(slot, g + SHOT_SCALE_GROUP_SIZE, gathered, lost);
    add_partial(slot, g + 2u * SHOT_SCALE_GROUP_SIZE, gathered, lost);
    add_partial(slot, g + 3u * SHOT_SCALE_GROUP_SIZE, gathered, lost);
  }

  // Open and total weight of the pixels inside the unit disk (the hemisphere), from one pixel in
  // every step x step block: a 64 x 64 sample of the map is plenty for a 1% tolerance, and
  // reading all of a 256 x 256 map for 32 shooters cost 8 times the receivers themselves.
  float open = 0.0, all = 0.0;
  const uint res = s.info.w;
  const uint step = max(1u, res / 64u), samples = res / step;
  const float inner_rim = 1.0 - 4.0 / float(res), inner_rim2 = inner_rim * inner_rim;
  const vec3 eye = shooter_eye(s);
  if (type != SHOOTER_DIRECTIONAL && params.closed_override == SHOT_CLOSED_FROM_MAP) {
    // The disk's weight does not depend on the map: all of it first, with no map read.
    for (uint p = lane; p < samples * samples; p += SHOT_SCALE_GROUP_SIZE) {
      const float q = pixel_q(sample_pixel(p % samples, p / samples, step), res);
      if (q < 1.0) all += sample_weight(q, type);
    }
    const float all_total = workgroup_sum(all);
    // Then the open weight, a few rows at a time (rows phase, phase + kPhases, ...): the weights
    // are not negative, so once the open weight found so far exceeds the tolerance the map is
    // open whatever the other rows show, and they are not read. A map that sees out of a scene
    // (the Cornell box's missing wall) is decided after a sixteenth of its rows, or a few; there
    // each open sample read its whole 3 x 3 neighbourhood, most of it cache misses, and this pass cost
    // 0.061 ms of a 1.2 ms shot (docs/performance.md, 2026-12-24). A closed map reads every row,
    // as before.
    for (uint phase = 0; phase < kPhases; ++phase) {
      const uint rows = phase < samples ? (samples - phase + kPhases - 1u) / kPhases : 0u;
      for (uint p = lane; p < rows * samples; p += SHOT_SCALE_GROUP_SIZE) {
        const ivec2 pixel = sample_pixel(p % samples, (p / samples) * kPhases + phase, step);
        const float q = pixel_q(pixel, res);
        if (q < inner_rim2 && !near_receiver(pixel, slot, int(res) - 1, eye)) open += sample_weight(q, type);
      }
      if (phase + 1u < kPhases && workgroup_sum(open) > kOpenTolerance * all_total) break;
    }
  }
  // Within each subgroup by subgroupAdd, then across the subgroups behind one barrier: a tree
  // over shared memory took eight, and lavapipe switches every invocation at each.
  const vec3 subgroup_sums = subgroupAdd(vec3(gathered, open, all));
  if (subgroupElect()) shared_sums[gl_SubgroupID] = subgroup_sums;
  barrier();
  if (lane != 0) return;
  vec3 sums = vec3(0.0);
  for (uint g = 0; g < gl_NumSubgroups; ++g) sums += shared_sums[g];
  const float total_gathered = sums.x;
  // What the shooter sends through this hemisphere, in the receivers' unit: w_i A_i for an
  // element (its form factor to everything is 1), the falloff's integral for a light.
  const float whole = type == SHOOTER_ELEMENT ? s.axis_y.w * s.axis_z.w : s.shape.w;
  const bool closed_map = sums.z > 0.0 && sums.y <= kOpenTolerance * sums.z;
  const bool closed = type != SHOOTER_DIRECTIONAL &&
                      (params.closed_override == SHOT_CLOSED_FROM_MAP ? closed_map : params.closed_override == SHOT_CLOSED);
  float scale = 1.0;
  if (params.normalize != 0u && type != SHOOTER_DIRECTIONAL && total_gathered > 0.0)
    scale = closed ? whole / total_gathered : min(1.0, whole / total_gathered);
  shot_scale[slot] = vec4(scale, total_gathered, whole, closed ? 1.0 : 0.0);
}
