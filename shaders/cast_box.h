// GLSL only (visibility_cast.comp.glsl, and visibility_sort.comp.glsl to size the cast's work):
// which pixels of a shooter's map the cast pass tests for a piece, the box of the piece's image.
// One definition, so the sort's count of a record's chunks is the count the cast then needs.
#ifndef RADBAKE_CAST_BOX_H
#define RADBAKE_CAST_BOX_H

// The map position of a direction of any length (not opposite the axis).
vec2 to_map(vec3 d) { return d.xy / (length(d) + d.z); }

// Grows [lo, hi] by the image of the edge from a to b (the great circle's plane: normal n =
// a x b). The stereographic map takes a great circle to a circle (a line through the centre if
// it holds the axis), so the arc's box is its ends' and those of the circle's four extreme points
// that lie on the arc, between a and b.
void add_arc(vec3 a, vec3 b, vec3 n, inout vec2 lo, inout vec2 hi) {
  const vec2 pa = to_map(a), pb = to_map(b);
  lo = min(lo, min(pa, pb)), hi = max(hi, max(pa, pb));
  if (abs(n.z) < 1e-6 * length(n)) return;
  // 2x n.x + 2y n.y + (1 - x^2 - y^2) n.z = 0: centre n.xy / n.z, radius^2 = |centre|^2 + 1.
  const vec2 centre = n.xy / n.z;
  const float radius = sqrt(dot(centre, centre) + 1.0);
  const vec2 extremes[4] = vec2[4](vec2(radius, 0.0), vec2(-radius, 0.0), vec2(0.0, radius), vec2(0.0, -radius));
  for (uint e = 0u; e < 4u; ++e) {
    const vec2 p = centre + extremes[e];
    const vec3 d = map_to_direction(p);
    if (dot(cross(a, d), n) >= 0.0 && dot(cross(d, b), n) >= 0.0) lo = min(lo, p), hi = max(hi, p);
  }
}

// The box of the image of the piece with corners a0, a1, a2 (from the eye, in the shooter's
// frame; n0 = a1 x a2, n1 = a2 x a0, n2 = a0 x a1, its edges' planes) on a map of `side` pixels:
// its first and last pixel, with one pixel of margin around the pixel centres its three arcs
// bound. A corner near the point opposite the axis maps far out (to infinity at it): the whole
// map then.
void cast_box(vec3 a0, vec3 a1, vec3 a2, vec3 n0, vec3 n1, vec3 n2, uint side, out ivec2 from, out ivec2 to) {
  vec2 lo = vec2(1e30), hi = vec2(-1e30);
  const float lowest = min(min(a0.z / length(a0), a1.z / length(a1)), a2.z / length(a2));
  if (lowest < -0.9) {
    lo = vec2(-1.0), hi = vec2(1.0);
  } else {
    add_arc(a1, a2, n0, lo, hi);
    add_arc(a2, a0, n1, lo, hi);
    add_arc(a0, a1, n2, lo, hi);
    lo = max(lo, vec2(-1.0)), hi = min(hi, vec2(1.0));
  }
  const float pixels = float(side);
  from = max(ivec2(floor((lo * 0.5 + 0.5) * pixels - 1.5)), ivec2(0));
  to = min(ivec2(ceil((hi * 0.5 + 0.5) * pixels + 0.5)), ivec2(int(side) - 1));
}

#endif
