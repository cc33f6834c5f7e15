#version 450
// Receivers: one invocation per two texel elements (main) computes what each of the batch's
// shooters would send them, per unit of the shooter's power. For an element shooter i (w_i =
// 1/2 per face of a two-sided shooter) receiver j's factor is
//     f_ij = w_i * sum over sub-disks s of a cos(t_j) cos(t_i) / (pi r^2 + a),  a = A_i / m^2
// if j is visible in i's stereographic map; for a light, Lambert's law: cos(t_j) / r^2 (spot:
// times the cone falloff), or cos(t_j) for a directional light. The factors go to shot_factor
// (slot-major) and each subgroup's sum of f_ij A_j per slot to group_gathered; shot_scale.comp
// then decides how much of each shot may arrive and shot_apply.comp adds it. The same formulas
// as the CPU reference (server/engine/reference_solver.cpp), in float.
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#include "gpu_shared.h"

layout(local_size_x = RECEIVER_GROUP_SIZE) in;
#if RECEIVER_TEXELS != 2
#error "main() writes out a pair of receivers; receivers.cpp sizes the dispatch by RECEIVER_TEXELS"
#endif

#include "shooters.h"
// The buffers read or written per receiver and shooter are bound as storage texel buffers
// (imageBuffer), not storage buffers: lavapipe loads a storage buffer at a different index per
// invocation lane by lane, in a loop with a bounds test per lane, and a texel buffer in
// straight-line code, 3 to 10 times cheaper per load (docs/performance.md "Storage texel
// buffers", 2026-12-25).
layout(binding = 1, rgba32f) uniform readonly imageBuffer position_area;  // xyz, area
layout(binding = 2, rgba32f) uniform readonly imageBuffer normal_sided;   // xyz, 1 if two-sided
layout(binding = 3, r32ui) uniform readonly uimageBuffer element_triangle;
layout(binding = 4, r32ui) uniform readonly uimageBuffer visible_mask;
// The visibility maps, [slot * res^2 + y * res + x] for res = map_resolution: x the triangle
// (all ones where empty), y its depth's bits (visibility_compute_maps.h).
layout(binding = 5, rg32ui) uniform readonly uimageBuffer id_maps;
layout(binding = 6, rgba32f) uniform readonly imageBuffer planes;  // per scene triangle
layout(binding = 7, r32f) uniform readonly imageBuffer triangle_width;  // smallest altitude, m
layout(binding = 8, r32f) uniform writeonly imageBuffer shot_factor;  // [slot * element_count + j]
// One partial sum of f A per subgroup and slot: [slot * rows + row], row = workgroup * subgroups
// per workgroup + subgroup. Slot-major, so that conservation reads each slot's sums in a row: at
// 640^2 it took 33% less time than with [row * GPU_MAX_BATCH + slot] (docs/performance.md,
// 2026-12-25).
layout(std430, binding = 9) writeonly buffer GroupGathered { float group_gathered[]; };
layout(binding = 10, r32ui) uniform readonly uimageBuffer receiver_index;  // the elements that can receive, in chart order
layout(binding = 11, r32ui) uniform writeonly uimageBuffer receiver_slots;  // [j]: bit slot set where shot_factor was written
layout(binding = 12, rgba32f) uniform readonly imageBuffer triangle_corners;  // per scene triangle: 3 corners, xyz
// Per scene triangle t and edge k (corner k to k + 1): the triangle across it (gpu_shared.h).
layout(binding = 13, r32ui) uniform readonly uimageBuffer triangle_neighbours;  // [3 t + k]

layout(push_constant) uniform Push { ReceiverPush params; };
// 1: the pipeline for batches that hold a light of the scene (SHOOTER_LIGHT_RAYS), whose receivers
// test their own rays (visible_from_light). A constant, not a push constant: with the walk merely
// behind a uniform test the element shooters' loop ran 8% slower on lavapipe (docs/gpu.md "Lights").
layout(constant_id = 0) const uint kLightRays = 0u;

#include "stereographic.h"

const float kPi = 3.14159265358979;

// Which face of the receiver sees direction `to_shooter`: +1 front, -1 back (two-sided only), 0 none.
float facing(vec3 normal, bool two_sided, vec3 to_shooter) {
  const float c = dot(normal, to_shooter);
  return c > 0.0 ? 1.0 : (c < 0.0 && two_sided ? -1.0 : 0.0);
}

// Where a receiver lies as seen from one shooter, for the visibility test.
struct View {
  vec3 ray_origin, ray_direction;  // the receiver's own ray (directional: from beyond the scene)
  float depth;                     // along that ray, m
  vec2 map_xy;                     // where it looks itself up: its map position, moved inside the rim
};

// From the eye of an element, point or spot shooter.
View view_from_eye(const Shooter s, vec3 point) {
  View v;
  const vec3 local = to_shooter_frame(s, point);
  v.depth = length(local);
  const float inv_depth = 1.0 / max(v.depth, 1e-30);
  // direction_to_map(local / depth) with one division: d.xy / (1 + d.z) = local.xy / (depth + local.z).
  const vec2 xy = local.xy / (v.depth + local.z);
  // The map's rim (d.z = 0) is where triangles are clipped, and the clipped edges are chords of
  // the unit circle, so the outermost pixels may show nothing although a wall is there. Look up
  // from at least 1.5 pixels inside the rim: the plane test in visible() is along the receiver's
  // own ray, so the neighbouring pixel's triangle decides as well.
  const float radius2 = dot(xy, xy), inner = 1.0 - 3.0 / float(s.info.w);
  v.map_xy = radius2 > inner * inner ? xy * (inner * inversesqrt(radius2)) : xy;
  v.ray_origin = shooter_eye(s);
  v.ray_direction = (point - v.ray_origin) * inv_depth;
  return v;
}

View view_from(const Shooter s, vec3 point) {
  if (s.info.x != SHOOTER_DIRECTIONAL) return view_from_eye(s, point);
  View v;
  const vec3 local = to_shooter_frame(s, point);
  v.map_xy = local.xy / s.axis_x.w;
  v.depth = -local.z;
  v.ray_direction = -s.axis_z.xyz;
  v.ray_origin = point - v.ray_direction * v.depth;
  return v;
}

// The triangle shooter `slot`'s map shows where the receiver seen as `v` looks itself up (all
// ones where the map shows nothing).
uint map_id(const View v, uint slot, uint map_side) {
  const ivec2 pixel = clamp(ivec2((v.map_xy * 0.5 + 0.5) * float(map_side)), ivec2(0), ivec2(map_side - 1u));
  const uint res = params.map_resolution;
  return imageLoad(id_maps, int((slot * res + uint(pixel.y)) * res + uint(pixel.x))).x;
}

// Is the receiver on `triangle`, seen as `v`, visible where its map shows `stored_id`
// (map_id)? If the pixel shows its own triangle it is visible; otherwise the pixel shows some
// other triangle T, and the receiver is hidden when T's plane crosses the receiver's own ray in
// front of it. Testing against T's plane along the receiver's exact ray, rather than against a
// depth sampled at the pixel centre, needs no slope bias: a coplanar neighbouring triangle
// meets the ray at the receiver itself, so a wall cut into many triangles shows no seams, while
// an occluder even 0.1 mm in front still shadows. Only the pixel's choice of T is quantised.
bool visible(const View v, uint stored_id, uint triangle, vec4 own) {
  if (stored_id == triangle || stored_id == 0xffffffffu) return true;
  const vec4 plane = imageLoad(planes, int(stored_id));
  const float tolerance = v.depth * params.depth_bias + params.receiver_offset;
  // T hides the receiver only if its plane crosses the ray between eye and receiver: a crossing
  // behind the eye (t <= 0) hides nothing, and neither does a T seen edge-on, whose plane holds
  // the ray (falling back to a depth sampled at the pixel centre there lost 0.4% of a closed
  // box's light at coarse map resolutions).
  if (abs(dot(plane.xyz, v.ray_direction)) < 1e-4) return true;
  const float crossing = plane_distance(plane, v.ray_origin, v.ray_direction);
  if (!(crossing > 0.0 && crossing + tolerance < v.depth)) return true;
  // T's plane crosses the ray, but T itself can only hide the receiver if part of it lies on the
  // eye's side of the receiver's own triangle's plane: the ray from the eye runs wholly on that
  // side. A neighbour across a convex fold (the next facet of a sphere or a cylinder) lies wholly
  // behind it, yet its plane, extended over the receiver, crosses every ray to it: without this,
  // wherever a map pixel near the shared edge shows the neighbour the texel went black, in bands
  // along every facet edge of a curved mesh (docs/gpu.md "Convex folds").
  const float eye_side = -dot(own.xyz, v.ray_direction);
  if (abs(eye_side) < 1e-4) return false;
  const float toward_eye = sign(eye_side);
  const uint corner = stored_id * 3u;
  for (uint k = 0u; k < 3u; ++k)
    if ((dot(own.xyz, imageLoad(triangle_corners, int(corner + k)).xyz) - own.w) * toward_eye > params.receiver_offset) return false;
  return true;
}

const uint kWalkMiss = 0u, kWalkHit = 1u, kWalkUndecided = 2u;

// Does the receiver's own ray (v) meet the surface that triangle `start` is part of before it
// reaches the receiver? The ray's crossing with a triangle's plane lies either inside the
// triangle (a hit, if between the eye and the receiver) or outside one of its edges, and the walk
// goes on to the triangle across that edge. It has missed where that edge is a boundary, where
// the ray passes over a fold without meeting either side: a silhouette, seen as the two facing
// the ray opposite ways (their windings' agreement taken into account), and where the walk
// would go straight back. A non-manifold edge, a triangle seen edge-on, or more than
// LIGHT_WALK_STEPS triangles leave it undecided.
uint light_walk(const View v, uint start, float tolerance) {
  uint current = start, previous = TRIANGLE_BOUNDARY;
  float facing = 0.0, winding = 1.0;  // the last triangle's side towards the ray; -1 once windings flipped
  for (uint step = 0u; step < LIGHT_WALK_STEPS; ++step) {
    const uint c = current * 3u;
    const vec3 a = imageLoad(triangle_corners, int(c)).xyz;
    const vec3 e1 = imageLoad(triangle_corners, int(c + 1u)).xyz - a, e2 = imageLoad(triangle_corners, int(c + 2u)).xyz - a;
    // Moller-Trumbore: det is the cosine between ray and normal times twice the area.
    const vec3 p = cross(v.ray_direction, e2);
    const float det = dot(e1, p);
    if (!(abs(det) > 1e-4 * length(cross(e1, e2)))) return kWalkUndecided;
    const vec3 s = v.ray_origin - a, q = cross(s, e1);
    const float inv = 1.0 / det;
    const float w1 = dot(s, p) * inv, w2 = dot(v.ray_direction, q) * inv, w0 = 1.0 - w1 - w2;
    const float least = min(w0, min(w1, w2));
    // A crossing on the edge two triangles share is inside both by this margin, so rounding
    // cannot send the walk back and forth across it and let light through a closed mesh.
    if (least >= -1e-4) {
      const float t = dot(e2, q) * inv;
      return t > 0.0 && t + tolerance < v.depth ? kWalkHit : kWalkMiss;
    }
    const float side = det > 0.0 ? winding : -winding;
    if (step > 0u && side != facing) return kWalkMiss;
    facing = side;
    // Across the edge opposite the most negative weight: corner 0's is edge 1 (corners 1 to 2).
    const uint across = imageLoad(triangle_neighbours, int(c + (least == w0 ? 1u : (least == w1 ? 2u : 0u)))).x;
    if (across == TRIANGLE_NON_MANIFOLD) return kWalkUndecided;
    const uint next = across & ~TRIANGLE_WINDING_FLIPS;
    if (across == TRIANGLE_BOUNDARY || next == previous) return kWalkMiss;
    if ((across & TRIANGLE_WINDING_FLIPS) != 0u) winding = -winding;
    previous = current;
    current = next;
  }
  return kWalkUndecided;
}

// visible() for a light shooter. A light's shadows are hard, and visible() puts their edges where
// the map's pixel centres do: half a pixel out either way, so every texel the edge crosses is
// wholly lit or dark by the pixel grid (on a point-lit Blender scene 7.8% RMS from exact rays at
// 256^2 maps, 3.4% at 1024^2; docs/gpu.md "Lights"). Here the receiver's own ray decides: it is
// hidden where it meets, in front of it, the surface of a triangle that its pixel or one of the
// eight around it shows (light_walk). Where the walk from the pixel's own triangle is undecided,
// visible()'s plane test of that triangle stands; the neighbours count only where they are hit
// (their plane tests, reaching a pixel further, darkened edges again). A light is a shot or two
// per bake, so the nine lookups and the walks cost little.
bool visible_from_light(const View v, uint slot, uint map_side, uint triangle, vec4 own) {
  const ivec2 centre = clamp(ivec2((v.map_xy * 0.5 + 0.5) * float(map_side)), ivec2(0), ivec2(map_side - 1u));
  const uint res = params.map_resolution;
  uint ids[9];  // the pixel's first, then its neighbours
  for (int k = 0; k < 9; ++k) {
    const int around = (k + 4) % 9;  // 4 is the centre of the 3 x 3 block
    const ivec2 p = clamp(centre + ivec2(around % 3 - 1, around / 3 - 1), ivec2(0), ivec2(map_side - 1u));
    ids[k] = imageLoad(id_maps, int((slot * res + uint(p.y)) * res + uint(p.x))).x;
  }
  const float tolerance = v.depth * params.depth_bias + params.receiver_offset;
  for (uint k = 0u; k < 9u; ++k) {
    const uint id = ids[k];
    bool skip = id == triangle || id == 0xffffffffu;
    for (uint e = 0u; e < k; ++e) skip = skip || ids[e] == id;
    if (skip) continue;
    const uint walk = light_walk(v, id, tolerance);
    if (walk == kWalkHit || (walk == kWalkUndecided && k == 0u && !visible(v, id, triangle, own))) return false;
  }
  return true;
}

// One receiver's record, loaded once for the whole batch.
struct Receiver {
  vec4 position_area;  // xyz, area
  vec4 normal_sided;   // xyz, 1 if two-sided
  vec4 own_plane;      // its triangle's plane, for the convex-fold test of visible()
  uint j, triangle, seen_bits;
  float width;
  bool live;
};

Receiver load_receiver(uint k) {
  Receiver r;
  r.live = k < params.receiver_count;
  r.j = r.live ? imageLoad(receiver_index, int(k)).x : 0u;
  r.position_area = r.live ? imageLoad(position_area, int(r.j)) : vec4(0.0);
  r.normal_sided = r.live ? imageLoad(normal_sided, int(r.j)) : vec4(0.0, 0.0, 1.0, 0.0);
  r.triangle = r.live ? imageLoad(element_triangle, int(r.j)).x : 0u;
  // One load each for the whole batch (the mask holds a bit per slot), not one per shooter.
  r.seen_bits = r.live ? imageLoad(visible_mask, int(r.triangle)).x : 0u;
  r.width = r.live ? imageLoad(triangle_width, int(r.triangle)).x : 0.0;
  // One load per texel, not one per shooter.
  r.own_plane = r.live ? imageLoad(planes, int(r.triangle)) : vec4(0.0);
  return r;
}

bool has_slot(uint slots, uint slot) { return ((slots >> slot) & 1u) != 0u; }

// One sub-disk's term, from its r^2 and the receiver's cosine numerator (nj . d).
float subdisk_term(float r2, float cos_j_numerator, float sub_area) {
  return max(cos_j_numerator, 0.0) / (r2 * (kPi * r2 + sub_area));
}

// The point-to-disk sum over the m x m sub-disks of element shooter s, seen from receiver point
// pj with (facing) normal nj. Sub-disk (a, c) sits at d(a, c) = d0 + a du + c dv from the receiver,
// with du, dv the sub-disk steps along the shooter's tangent axes, so everything a sub-disk needs
// is a polynomial in (a, c): r^2 is quadratic (du and dv are orthogonal), the receiver's cosine
// numerator linear, and the shooter's constant (du and dv lie in its plane). Per sub-disk
// that leaves a few multiply-adds and one division:
//   a_s cos(t_j) cos(t_i) / (pi r^2 + a_s) = a_s (nj . d) (-ni . d) / (r^2 (pi r^2 + a_s)).
float subdisk_sum(const Shooter s, vec3 pj, vec3 nj, uint m) {
  const vec3 ni = s.axis_z.xyz;
  const float fm = float(m), sub_area = s.axis_z.w / (fm * fm);
  const vec3 du = s.axis_x.xyz * (s.shape.y / fm), dv = s.axis_y.xyz * (s.shape.z / fm);
  // d0: from the receiver to the centre of sub-disk (0, 0).
  const vec3 d0 = s.origin.xyz - pj - (du + dv) * (0.5 * (fm - 1.0));
  const float cos_i_numerator = -dot(ni, d0);  // the shooter's cosine times r, the same for every sub-disk
  const float uu = dot(du, du), vv = dot(dv, dv), d0u = 2.0 * dot(d0, du), d0v = 2.0 * dot(d0, dv);
  const float nd0 = dot(nj, d0), ndu = dot(nj, du), ndv = dot(nj, dv);
  float sum = 0.0;
  if (m == 2u) {
    // The default split, written out: the same sums in the same order as the loops below, so the
    // same answers bit for bit, without their iterations (on lavapipe each runs the lanes' mask
    // and loop-limit bookkeeping, and the two loops took 14% of this pass; docs/performance.md,
    // 2026-12-24).
    const float r2_0 = dot(d0, d0), r2_1 = r2_0 + (d0u + uu);
    const float r2_00 = r2_0, r2_01 = r2_0 + (d0v + vv), r2_10 = r2_1, r2_11 = r2_1 + (d0v + vv);
    const float cos_1 = nd0 + ndu;
    sum += subdisk_term(r2_00, nd0, sub_area);
    sum += subdisk_term(r2_01, nd0 + ndv, sub_area);
    sum += subdisk_term(r2_10, cos_1, sub_area);
    sum += subdisk_term(r2_11, cos_1 + ndv, sub_area);
    return sum * sub_area * max(cos_i_numerator, 0.0);
  }
  for (uint a = 0; a < m; ++a) {
    const float fa = float(a);
    const float r2_a = dot(d0, d0) + fa * (d0u + fa * uu);
    const float cos_j_a = nd0 + fa * ndu;
    for (uint c = 0; c < m; ++c) {
      const float fc = float(c);
      const float r2 = r2_a + fc * (d0v + fc * vv);
      sum += subdisk_term(r2, cos_j_a + fc * ndv, sub_area);
    }
  }
  return sum * sub_area * max(cos_i_numerator, 0.0);
}

// Irradiance per unit U at receiver j from element shooter `slot`. Element and light shooters
// have a function each, called from a loop each in main(): one function for both, branching on
// the type, made the receivers 7% slower on lavapipe although the branch is uniform and lavapipe
// skips a side no lane takes (docs/performance.md, 2026-12-24): the smaller loop bodies are the
// likelier cause.
float gather_element(const Shooter s, uint slot, const Receiver r) {
  const vec3 pj = r.position_area.xyz, nj = r.normal_sided.xyz;
  const vec3 ci = s.origin.xyz, ni = s.axis_z.xyz;
  const vec3 to_shooter = ci - pj;
  const float side_j = facing(nj, r.normal_sided.w != 0.0, to_shooter);
  // In front by more than the eye's offset, not by rounding: the two faces of a two-sided
  // texel lie in one plane, facing opposite ways, and a rounding-positive height made each the
  // other's receiver at r ~ 0 (an infinite factor; docs/elements.md "Sidedness"). A receiver
  // below the eye's height is outside the hemisphere the map shows anyway.
  const bool in_front = -dot(ni, to_shooter) > params.receiver_offset && side_j != 0.0 && r.j != s.info.y;
  if (!in_front) return 0.0;
  // The map is looked up before the form factor is computed, not after: the lookup misses the
  // cache more often than not (a batch's maps are 16 MiB at 256^2), and computed first its load
  // is under way while the form factor's arithmetic runs. On lavapipe that made the receivers 5%
  // faster (docs/performance.md, 2026-12-24), with the same answers bit for bit.
  const View v = view_from_eye(s, pj);
  const uint stored_id = params.test_visibility != 0u ? map_id(v, slot, s.info.w) : 0xffffffffu;
  const float area_i = s.axis_z.w, side_x = s.shape.y, side_y = s.shape.z;
  // Near field (within two shooter widths): the disk approximation saturates; split finer, and
  // for a patch finer still, so no sub-disk is wider than half the receiver's distance to the
  // nearest point of the shooter's rectangle.
  const float r2_centre = dot(to_shooter, to_shooter);
  const uint near = r2_centre < 4.0 * area_i ? max(params.subdisks, params.near_subdisks) : params.subdisks;
  const vec3 rel = -to_shooter;
  const vec2 outside = max(abs(vec2(dot(rel, s.axis_x.xyz), dot(rel, s.axis_y.xyz))) - 0.5 * vec2(side_x, side_y), vec2(0.0));
  const float r_near = sqrt(dot(outside, outside) + dot(rel, ni) * dot(rel, ni));
  const float wanted = 2.0 * max(side_x, side_y) / max(r_near, 1e-30);
  const uint m = max(near, uint(min(ceil(wanted), float(MAX_SUBDISKS))));
  // F(dA_j -> A_i) is a share of j's hemisphere, at most 1. The point-to-disk sum is not bounded
  // so: each sub-disk tends to 1 as the receiver nears it, and a sliver texel at a chart's
  // corner, a fraction of a millimetre from a neighbouring face's sliver, got m^2 (6e5 W/m^2
  // in the two-sided room of tests/unit/two_sided_test.cpp, on 1e-11 m^2).
  const float factor = min(subdisk_sum(s, pj, nj * side_j, m), 1.0) * s.axis_y.w;
  if (!(factor > 0.0)) return 0.0;
  if (!visible(v, stored_id, r.triangle, r.own_plane)) return 0.0;
  return factor;
}

// Irradiance per unit intensity at receiver j from light shooter `slot` (point, spot or
// directional): Lambert's law.
float gather_light(const Shooter s, uint slot, const Receiver r) {
  const vec3 pj = r.position_area.xyz, nj = r.normal_sided.xyz;
  const uint type = s.info.x;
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
    if (dz < 0.0 || (dz == 0.0 && (s.info.z & SHOOTER_RIM_INSIDE) == 0u)) return 0.0;
    if (type == SHOOTER_SPOT) scale *= spot_falloff(s, -to_light);
  }
  const float side_j = facing(nj, r.normal_sided.w != 0.0, to_light);
  if (side_j == 0.0 || scale <= 0.0) return 0.0;
  const float factor = scale * dot(nj * side_j, to_light);
  if (!(factor > 0.0)) return 0.0;
  if (params.test_visibility != 0u) {
    const View v = view_from(s, pj);
    if (kLightRays != 0u && (s.info.z & SHOOTER_LIGHT_RAYS) != 0u ? !visible_from_light(v, slot, s.info.w, r.triangle, r.own_plane)
                                : !visible(v, map_id(v, slot, s.info.w), r.triangle, r.own_plane))
      return 0.0;
  }
  return factor;
}

// Can shooter `slot` send receiver j anything? A few operations per shooter, against the full
// form factor and visibility test, and false only where gather_element() or gather_light()
// would return 0:
//   - facing: the receiver lies behind an element shooter's plane, is the shooter itself, lies
//     outside a light's hemisphere, or shows the shooter a face that does not receive;
//   - culling: the map did not show the receiver's triangle, and the triangle is wide enough
//     (smallest altitude over distance, against four pixels at the map's centre) that showing
//     nothing means hidden: a sub-pixel triangle may fall between pixel centres. Never within
//     the rim band where visible() moves its lookup inside the rim: a triangle whose edge lies
//     in the hemisphere's plane (a wall cut at the light's height) is clipped to nothing, so
//     the map never shows it, yet its receivers on that edge count as inside
//     (SHOOTER_RIM_INSIDE). (Culling them lost a light's brightest row of texels in a closed
//     box; the closed shot then scaled the rest up by 19%.)
// Distances are compared squared, so no square root is taken.
bool unculled(const Shooter s, vec3 pj, bool seen, float width) {
  if (params.test_visibility == 0u || seen) return true;
  const vec3 rel = pj - shooter_eye(s);
  const float height = dot(rel, s.axis_z.xyz);
  const float res = float(s.info.w);
  if (s.info.x == SHOOTER_DIRECTIONAL) return !(width > -height * 16.0 / res);
  // Within the rim band: the map radius of direction d, sqrt((1 - d.z) / (1 + d.z)), exceeds
  // 1 - 3 / res exactly when d.z < (1 - inner^2) / (1 + inner^2).
  const float inner = 1.0 - 3.0 / res, rim_dz = (1.0 - inner * inner) / (1.0 + inner * inner);
  const float depth2 = dot(rel, rel);
  const bool near_rim = height < 0.0 || height * height < rim_dz * rim_dz * depth2;
  const float wide = 16.0 / res;
  return near_rim || !(width * width > depth2 * wide * wide);
}

// Can some receiver of the subgroup, its positions inside the box [lo, hi] and its (facing)
// normals inside [normal_lo, normal_hi], receive from element shooter s? False only where every
// one lies less than the eye's offset in front of the shooter's plane (gather_element's in_front,
// which makes its factor 0) or faces away from the shooter's centre (could_reach_element), each
// bounded over the boxes with room to spare for float rounding. A test per shooter and subgroup
// instead of one per shooter and receiver.
bool subgroup_may_receive(const Shooter s, vec3 lo, vec3 hi, vec3 normal_lo, vec3 normal_hi) {
  const vec3 o = s.origin.xyz, axis = s.axis_z.xyz;
  const vec3 below = axis * (lo - o), above = axis * (hi - o);
  const vec3 height_terms = max(below, above);  // the most of axis_k (p_k - o_k) over the box
  const float margin = 1e-5 * (dot(abs(below) + abs(above), vec3(1.0)) + 1e-6);
  if (height_terms.x + height_terms.y + height_terms.z < params.receiver_offset - margin) return false;
  // n . (o - p), both in boxes: per component the most of the four corner products.
  const vec3 d_lo = o - hi, d_hi = o - lo;
  const vec3 facing_terms = max(max(normal_lo * d_lo, normal_lo * d_hi), max(normal_hi * d_lo, normal_hi * d_hi));
  const float facing_margin = 1e-5 * (dot(max(abs(normal_lo), abs(normal_hi)), max(abs(d_lo), abs(d_hi))) + 1e-6);
  return facing_terms.x + facing_terms.y + facing_terms.z >= -facing_margin;
}

// could_reach for an element shooter, and for a light (as gather_element and gather_light).
bool could_reach_element(const Shooter s, uint slot, const Receiver r) {
  const vec3 pj = r.position_area.xyz, to_shooter = s.origin.xyz - pj;
  if (!(dot(s.axis_z.xyz, to_shooter) < 0.0) || r.j == s.info.y || facing(r.normal_sided.xyz, r.normal_sided.w != 0.0, to_shooter) == 0.0) return false;
  return unculled(s, pj, has_slot(r.seen_bits, slot), r.width);
}

bool could_reach_light(const Shooter s, uint slot, const Receiver r) {
  const vec3 pj = r.position_area.xyz, nj = r.normal_sided.xyz;
  const bool two_sided_j = r.normal_sided.w != 0.0;
  const uint type = s.info.x;
  const vec3 to_shooter = s.origin.xyz - pj;  // directional: unused
  if (type == SHOOTER_DIRECTIONAL) {
    if (facing(nj, two_sided_j, s.axis_z.xyz) == 0.0) return false;
  } else {
    const float dz = dot(to_shooter, s.axis_z.xyz);  // minus the receiver's height over the hemisphere's plane
    if (dz > 0.0 || (dz == 0.0 && (s.info.z & SHOOTER_RIM_INSIDE) == 0u) || facing(nj, two_sided_j, to_shooter) == 0.0) return false;
    // Outside a spot's outer cone its falloff is zero (glTF caps the cone at 90 degrees, so the
    // cosine is not negative): cos(angle) <= cos_outer, squared.
    if (type == SHOOTER_SPOT) {
      const float along = -dot(s.spot.xyz, to_shooter);
      if (along <= 0.0 || along * along <= s.spot.w * s.spot.w * dot(to_shooter, to_shooter)) return false;
    }
  }
  return unculled(s, pj, has_slot(r.seen_bits, slot), r.width);
}

// One slot's factor for receiver r, stored where r can receive from the slot (`reachable`), and
// returned as f A for the workgroup's sum. Element and light shooters have a function each, in
// loops of their own: see gather_element().
float keep_element(const Shooter s, uint slot, const Receiver r, uint reachable) {
  const bool mine = has_slot(reachable, slot);
  const float f = mine ? gather_element(s, slot, r) : 0.0;
  if (mine) imageStore(shot_factor, int(slot * params.element_count + r.j), vec4(f));
  return f * r.position_area.w;
}

float keep_light(const Shooter s, uint slot, const Receiver r, uint reachable) {
  const bool mine = has_slot(reachable, slot);
  const float f = mine ? gather_light(s, slot, r) : 0.0;
  if (mine) imageStore(shot_factor, int(slot * params.element_count + r.j), vec4(f));
  return f * r.position_area.w;
}

void main() {
  // Each invocation computes two receivers, a workgroup's width apart (so each subgroup's lanes
  // still hold consecutive receivers), reading each shooter once for both and summing their
  // f A before the subgroup's sum: on lavapipe the receivers pass took 15% less time than with
  // one receiver per invocation, and 7% more with four, whose state no longer fits the
  // registers (docs/performance.md, 2026-12-24). The pair is written out: the same as a loop
  // over two-element arrays, marked [[unroll]], ran 15% slower than one receiver per invocation.
  // Lavapipe ends an invocation's loops after 65535 iterations in all (docs/gpu.md "Cut
  // pieces"): per slot and receiver the sub-disk loops run at most m + m^2 (m <= MAX_SUBDISKS),
  // and only near-field slots come near that, so a pair stays far below it.
  const uint first = gl_WorkGroupID.x * (RECEIVER_GROUP_SIZE * RECEIVER_TEXELS) + gl_LocalInvocationID.x;
  const uint second = first + RECEIVER_GROUP_SIZE;
  // The effect plan may leave out elements no source can reach (docs/effects.md): their factors
  // stay zero and are never read.
  const Receiver r0 = load_receiver(first), r1 = load_receiver(second);
  // The shooters that can reach each receiver, then those any invocation of the subgroup needs:
  // only they get the full form factor and visibility test. A SIMD device runs a branch for
  // the whole subgroup when any lane takes it (lavapipe skips it only when none does), so the
  // loops below run once per shooter that some receiver of the subgroup can receive from. Only
  // the factors of the shooters in `reachable` are written, and receiver_slots tells
  // shot_apply.comp which.
  uint element_slots = 0u;  // the same for every invocation
  for (uint slot = 0; slot < params.shooter_count; ++slot)
    if (shooter_type(slot) == SHOOTER_ELEMENT) element_slots |= 1u << slot;
  const uint all_slots = params.shooter_count >= 32u ? 0xffffffffu : (1u << params.shooter_count) - 1u;
  const uint light_slots = all_slots & ~element_slots;
  // The element shooters some receiver of the subgroup may receive from: the subgroup's lanes
  // test the slots in turn against its receivers' bounds (subgroup_may_receive), so the loop
  // below skips the others for every lane: the receivers took 6% less time on the Cornell box and
  // 13% less on Debian's 2CylinderEngine (docs/performance.md, 2026-12-25).
  const vec3 far = vec3(3.0e38);
  const vec3 lo = subgroupMin(min(r0.live ? r0.position_area.xyz : far, r1.live ? r1.position_area.xyz : far));
  const vec3 hi = subgroupMax(max(r0.live ? r0.position_area.xyz : -far, r1.live ? r1.position_area.xyz : -far));
  // A two-sided receiver faces either way: its normal's box holds both.
  const vec3 n0 = r0.normal_sided.xyz, n1 = r1.normal_sided.xyz;
  const vec3 n0_lo = r0.normal_sided.w != 0.0 ? -abs(n0) : n0, n0_hi = r0.normal_sided.w != 0.0 ? abs(n0) : n0;
  const vec3 n1_lo = r1.normal_sided.w != 0.0 ? -abs(n1) : n1, n1_hi = r1.normal_sided.w != 0.0 ? abs(n1) : n1;
  const vec3 normal_lo = subgroupMin(min(r0.live ? n0_lo : far, r1.live ? n1_lo : far));
  const vec3 normal_hi = subgroupMax(max(r0.live ? n0_hi : -far, r1.live ? n1_hi : -far));
  uint lane_slots = 0u;
  for (uint slot = gl_SubgroupInvocationID; slot < params.shooter_count; slot += gl_SubgroupSize)
    if (has_slot(element_slots, slot) && subgroup_may_receive(shooter_at(slot), lo, hi, normal_lo, normal_hi)) lane_slots |= 1u << slot;
  const uint candidate_slots = subgroupOr(lane_slots);
  uint reachable0 = 0u, reachable1 = 0u;
  // A loop per shooter type, as below: one loop branching on the type was 5% slower.
  for (uint todo = candidate_slots; todo != 0u; todo &= todo - 1u) {
    const uint slot = findLSB(todo);
    const Shooter s = shooter_at(slot);
    if (r0.live && could_reach_element(s, slot, r0)) reachable0 |= 1u << slot;
    if (r1.live && could_reach_element(s, slot, r1)) reachable1 |= 1u << slot;
  }
  for (uint todo = light_slots; todo != 0u; todo &= todo - 1u) {
    const uint slot = findLSB(todo);
    const Shooter s = shooter_at(slot);
    if (r0.live && could_reach_light(s, slot, r0)) reachable0 |= 1u << slot;
    if (r1.live && could_reach_light(s, slot, r1)) reachable1 |= 1u << slot;
  }
  if (r0.live) imageStore(receiver_slots, int(r0.j), uvec4(reachable0));
  if (r1.live) imageStore(receiver_slots, int(r1.j), uvec4(reachable1));
  const uint subgroup_slots = subgroupOr(reachable0 | reachable1);
  // The sum of f A per slot over the pair, then over the subgroup by subgroupAdd: one partial sum
  // per subgroup and slot, which shot_scale.comp adds up. Not across the workgroup's subgroups
  // through shared memory: that needs a barrier, at which lavapipe switches every invocation,
  // and without it this pass took 6% less time (docs/performance.md, 2026-12-25).
  // receivers.cpp sizes the buffer by Context::subgroups_per_workgroup, this gl_NumSubgroups.
  const uint row = gl_WorkGroupID.x * gl_NumSubgroups + gl_SubgroupID, rows = gl_NumWorkGroups.x * gl_NumSubgroups;
  for (uint slot = gl_SubgroupInvocationID; slot < params.shooter_count; slot += gl_SubgroupSize)
    if (!has_slot(subgroup_slots, slot)) group_gathered[slot * rows + row] = 0.0;
  for (uint todo = subgroup_slots & element_slots; todo != 0u; todo &= todo - 1u) {
    const uint slot = findLSB(todo);
    const Shooter s = shooter_at(slot);
    const float subgroup_sum = subgroupAdd(keep_element(s, slot, r0, reachable0) + keep_element(s, slot, r1, reachable1));
    if (subgroupElect()) group_gathered[slot * rows + row] = subgroup_sum;
  }
  for (uint todo = subgroup_slots & light_slots; todo != 0u; todo &= todo - 1u) {
    const uint slot = findLSB(todo);
    const Shooter s = shooter_at(slot);
    const float subgroup_sum = subgroupAdd(keep_light(s, slot, r0, reachable0) + keep_light(s, slot, r1, reachable1));
    if (subgroupElect()) group_gathered[slot * rows + row] = subgroup_sum;
  }
}
