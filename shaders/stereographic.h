// GLSL only (included by the visibility and receiver shaders): the one definition of the map
// from world space to a shooter's visibility map and back.
//
// Element and light shooters: with d the unit direction from the eye in the shooter's frame
// (axis_x, axis_y, axis_z), the stereographic projection d.xy / (1 + d.z) takes the hemisphere
// around axis_z onto the unit disk, and the map's pixels cover [-1, 1]^2. Directional lights:
// an orthographic map of half extent axis_x.w along -axis_z.
#ifndef RADBAKE_STEREOGRAPHIC_H
#define RADBAKE_STEREOGRAPHIC_H

vec3 shooter_eye(const Shooter s) { return s.origin.xyz + s.axis_z.xyz * s.origin.w; }

vec3 to_shooter_frame(const Shooter s, vec3 world) {
  const vec3 rel = world - shooter_eye(s);
  return vec3(dot(rel, s.axis_x.xyz), dot(rel, s.axis_y.xyz), dot(rel, s.axis_z.xyz));
}

// Map position ([-1, 1]^2, the hemisphere its unit disk) of a unit direction in the shooter's frame.
vec2 direction_to_map(vec3 d) { return d.xy / (1.0 + d.z); }

// The inverse: the unit direction in the shooter's frame at map position (u, v),
// (2u, 2v, 1 - u^2 - v^2) / (1 + u^2 + v^2).
vec3 map_to_direction(vec2 map_xy) {
  const float q = dot(map_xy, map_xy);
  return vec3(2.0 * map_xy, 1.0 - q) / (1.0 + q);
}

// Clip-space position of a world-space point in shooter s's map, and its clip distance (the
// height over the hemisphere's plane, as a direction cosine). Written homogeneously,
// (d.x, d.y, depth * (1 + d.z), 1 + d.z) for the unit direction d, so the clipper cuts pieces
// that cross the shooter's plane in homogeneous space, where the vertices behind the plane are
// still finite. Depth is the distance from the eye over the depth range (power.w). A
// directional light: xy over the scene's bounding sphere, depth from a plane beyond the scene.
vec4 map_position(const Shooter s, vec3 world, out float clip_distance) {
  const vec3 local = to_shooter_frame(s, world);
  const float depth_range = s.power.w;
  if (s.info.x == SHOOTER_DIRECTIONAL) {
    clip_distance = 1.0;
    return vec4(local.xy / s.axis_x.w, -local.z / depth_range, 1.0);
  }
  const float r = length(local);
  const vec3 d = local / max(r, 1e-30);
  const float w = 1.0 + d.z;
  clip_distance = d.z;
  return vec4(d.x, d.y, (r / depth_range) * w, w);
}

// Segments for the edge from a to b (shooter frame, the eye at the origin): by the angle between
// their directions, computed stably for nearly equal and nearly opposite ones. The sort pass
// and the tessellation control stage both call it, so a piece the sort sends down the plain
// path is exactly one the tessellation stages would have left whole.
float edge_level(vec3 a, vec3 b, float max_edge_angle) {
  const vec3 da = a / max(length(a), 1e-30), db = b / max(length(b), 1e-30);
  const float angle = 2.0 * asin(clamp(0.5 * length(da - db), 0.0, 1.0));
  return clamp(ceil(angle / max_edge_angle), 1.0, 64.0);
}

// The ray through map position `map_xy` (the inverse projection).
void map_ray(const Shooter s, vec2 map_xy, out vec3 origin, out vec3 direction) {
  if (s.info.x == SHOOTER_DIRECTIONAL) {
    origin = shooter_eye(s) + (s.axis_x.xyz * map_xy.x + s.axis_y.xyz * map_xy.y) * s.axis_x.w;
    direction = -s.axis_z.xyz;
  } else {
    const vec3 local = map_to_direction(map_xy);
    origin = shooter_eye(s);
    direction = s.axis_x.xyz * local.x + s.axis_y.xyz * local.y + s.axis_z.xyz * local.z;
  }
}

// Distance along a ray to a plane (unit normal, n . p); negative or huge when it misses.
float plane_distance(vec4 plane, vec3 origin, vec3 direction) {
  return (plane.w - dot(plane.xyz, origin)) / dot(plane.xyz, direction);
}

// The depth a map stores where a triangle of `plane` covers map position `map_xy`: the exact
// distance along that position's ray over the depth range (power.w), since no quantity
// interpolates linearly across a triangle under the stereographic map. Where the plane is seen
// edge-on, or the ray misses it, the rasteriser's `interpolated` depth stands. The fragment
// stage and the small pieces' compute rasteriser (visibility_raster.comp) both call it.
float map_depth(const Shooter s, vec2 map_xy, vec4 plane, float interpolated) {
  vec3 ray_origin, ray_direction;
  map_ray(s, map_xy, ray_origin, ray_direction);
  const float exact = plane_distance(plane, ray_origin, ray_direction) / s.power.w;
  const bool usable = abs(dot(plane.xyz, ray_direction)) > 1e-4 && exact >= 0.0 &&
                      abs(exact - interpolated) < 0.25 * interpolated + 1e-3;
  return usable ? clamp(exact, 0.0, 1.0) : interpolated;
}

// A spot light's falloff towards unit direction `from_light`: t^2, t running from 0 at the outer
// cone to 1 at the inner one, as in the reference (server/engine/solver.cpp spot_attenuation).
float spot_falloff(const Shooter s, vec3 from_light) {
  const float cos_outer = s.spot.w, cos_inner = s.shape.x;
  const float t = clamp((dot(s.spot.xyz, from_light) - cos_outer) / max(cos_inner - cos_outer, 1e-9), 0.0, 1.0);
  return t * t;
}

// The side of shooter s's map, as VisibilityPass::record draws it: its info.w, at most the maps'
// allocated side `resolution` (which stands where info.w is 0).
uint shooter_map_side(const Shooter s, uint resolution) { return s.info.w > 0u ? min(s.info.w, resolution) : resolution; }

// Map position of a pixel centre: pixel (0, 0) covers [-1, -1 + 2/res]^2.
vec2 pixel_centre(vec2 pixel, float resolution) { return (pixel + 0.5) / resolution * 2.0 - 1.0; }

#endif
