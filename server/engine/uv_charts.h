// Charts for a generated lightmap atlas (atlas.h): the scene's triangles cut into charts of
// bounded normal deviation, each flattened to the plane in metres.
//
// Segmentation grows each chart from the largest free triangle, always taking next the
// neighbour whose normal lies closest to the chart's area-weighted average normal, and stops a
// chart where every neighbour lies more than lightmap.chart_angle_deg from that average. The
// average, not the first triangle, so a smooth surface of CAD facets or a sphere becomes a few
// caps rather than one chart per facet ring. A chart whose normals all lie within a hair of its
// average is projected onto its plane (exact, as before); a curved one is flattened by a least
// squares conformal map (LSCM, Levy et al. 2002) on Eigen's sparse Cholesky, then scaled so
// its flat area equals its surface area. A flattening that folds a triangle over, lays its
// boundary across itself, or stretches more than 1% of the chart's area outside [0.5, 2] of its
// mean density, is cut again at half the angle, down to planar charts, which cannot fold.
#pragma once

#include <array>
#include <vector>

#include "math.h"
#include "scene.h"

namespace radbake {

// Triangles sharing an edge, found by welding vertex positions (glTF meshes often split vertices
// for normals or UVs, so indices alone miss neighbours): neighbours[t][k] across the edge from
// corner k to k + 1, or -1 at a boundary or non-manifold edge. vertex[t][k]: the welded vertex.
// edge_uses[t][k]: how many triangles share that edge (1 at a boundary, more than 2 where it is
// non-manifold).
struct Welding {
  std::vector<std::array<int, 3>> vertex;
  std::vector<std::array<int, 3>> neighbours;
  std::vector<std::array<int, 3>> edge_uses;
  int vertex_count = 0;
};
Welding weld_triangles(const Scene& scene);

struct UvChart {
  std::vector<int> triangles;
  std::vector<std::array<Vec2, 3>> corners;  // per member triangle, metres in the chart's plane
  bool curved = false;                       // flattened by LSCM, not projected
  Vec2 lo, hi;                               // extent of the corners, metres; width >= height
};

// chart_of[t]: the chart of triangle t. A chart of less than `min_chart_area` (m^2) joins a
// neighbour where their normals stay within 80 degrees of their average and the two flatten, and
// failing that any neighbour it flattens with, across a crease too.
std::vector<UvChart> make_uv_charts(const Scene& scene, double max_angle_deg, double min_chart_area, std::vector<int>& chart_of);

}  // namespace radbake
