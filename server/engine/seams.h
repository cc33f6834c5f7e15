// Lightmap seams: where a surface goes on in 3D but its lightmap UVs jump (one chart's border
// meets another chart, or the same chart elsewhere). A bilinear lookup on either side of such an
// edge reads different texels, so an engine draws a line along it even where the light is
// smooth. stitch_seams moves texel values by least squares so that lookups along every seam agree
// from both sides, changing covered texels as little as it can (docs/outputs.md "Seams").
#pragma once

#include <cstdint>
#include <vector>

#include "atlas.h"
#include "math.h"
#include "scene.h"

namespace radbake {

// One 3D edge shared by two triangles whose lightmap UVs differ along it: its endpoints P and Q
// in the atlas ([0, 1]^2) as each side maps them.
struct SeamEdge {
  std::uint32_t triangle_a = 0, triangle_b = 0;
  Vec2 a_p, a_q;  // on triangle_a
  Vec2 b_p, b_q;  // on triangle_b
};

// The seams where the surface is smooth, so the light is continuous across them: the two
// triangles' shading normals (NORMAL) agree at both ends of the edge, or, where a triangle has no
// NORMAL (glTF then shades it flat), their face normals agree (coplanar). A hard edge, e.g. a
// room's corner, is left alone: the light genuinely steps there. Edges shared by more than two
// triangles are left alone too. `face_is_back` (per scene triangle, may be empty): the lightmap
// stores that triangle's back face (two-sided texels, elements.h), whose normal is reversed.
std::vector<SeamEdge> find_smooth_seams(const Scene& scene, const Atlas& atlas, const std::vector<std::uint8_t>& face_is_back = {});

struct SeamStitch {
  std::size_t edges = 0;
  std::size_t samples = 0;            // lookups compared, both sides (about 3 per texel of edge)
  std::size_t texels_solved = 0;      // texels under those lookups: the least-squares unknowns
  std::size_t covered_texels_changed = 0;
  // Relative difference of the two sides' bilinear lookups, |a - b| / mean(a, b), over the
  // samples that are not black: median, 95th percentile and largest, before and after.
  double before_median = 0, before_p95 = 0, before_max = 0;
  double after_median = 0, after_p95 = 0, after_max = 0;
  // The largest change of a covered texel, relative to the mean covered texel (luminance).
  double largest_covered_change = 0;
};

// Stitches `rgba` (res x res RGBA floats, alpha > 0 on covered texels; dilated beforehand, so the
// texels outside a chart start from their neighbours' values) along `seams`. Minimises
//   sum over texels of w (x - x0)^2  +  lambda * sum over samples of (lookup_a(x) - lookup_b(x))^2
// with w = 1 on covered texels and a small weight on the dilated ones, which exist to be filtered
// and so take most of the change. Alpha is left as it was; values stay >= 0.
SeamStitch stitch_seams(std::vector<float>& rgba, int res, const std::vector<SeamEdge>& seams);

}  // namespace radbake
