#include "atlas.h"

#include "chart_packing.h"
#include "number_text.h"
#include "uv_charts.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iterator>
#include <map>
#include <numeric>
#include <optional>
#include <set>
#include <string>
#include <unordered_map>

namespace radbake {
namespace {

struct UnionFind {
  std::vector<int> parent;
  explicit UnionFind(std::size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0); }
  int find(int a) {
    while (parent[a] != a) a = parent[a] = parent[parent[a]];
    return a;
  }
  void unite(int a, int b) { parent[find(a)] = find(b); }
};

// "; lightmap.resolution=N fits" with the smallest power of two that would, for a refusal.
std::string fitting_resolution(const std::vector<UvChart>& charts, double density, int resolution, int padding) {
  for (int r = std::max(resolution, 1) * 2; r <= 16384; r *= 2)
    if (pack_charts(charts, density, r, padding)) return "; lightmap.resolution=" + std::to_string(r) + " fits";
  return "";
}

// How evenly the atlas spends its texels: each triangle's UV area over its surface area, against
// the atlas's mean (total UV area over total surface), area-weighted quantiles.
AtlasStretch measure_stretch(const Scene& scene, const Atlas& atlas) {
  std::vector<std::pair<double, double>> ratio;  // (uv area / surface area, surface area)
  double uv_total = 0, surface_total = 0;
  for (std::size_t t = 0; t < scene.triangles.size(); ++t) {
    const auto& uv = atlas.uv[t];
    const double uv_area = 0.5 * std::abs((uv[1].x - uv[0].x) * (uv[2].y - uv[0].y) - (uv[2].x - uv[0].x) * (uv[1].y - uv[0].y));
    const double area = scene.triangles[t].area();
    ratio.push_back({uv_area / area, area});
    uv_total += uv_area, surface_total += area;
  }
  AtlasStretch out;
  if (!(uv_total > 0)) return out;
  const double mean = uv_total / surface_total;
  for (auto& [r, a] : ratio) r /= mean;
  std::sort(ratio.begin(), ratio.end());
  double within = 0, seen = 0;
  std::array<double*, 3> at = {&out.p05, &out.p50, &out.p95};
  std::array<double, 3> level = {0.05, 0.5, 0.95};
  std::size_t next = 0;
  for (const auto& [r, a] : ratio) {
    if (r >= 0.5 && r <= 2) within += a;
    seen += a;
    while (next < 3 && seen >= level[next] * surface_total) *at[next++] = r;
  }
  while (next < 3) *at[next++] = ratio.back().first;
  out.within_half_to_double = within / surface_total;
  return out;
}

Atlas from_texcoord1(const Scene& scene, const Settings& settings) {
  Atlas atlas;
  atlas.resolution = settings.lightmap_resolution;
  atlas.uv.resize(scene.triangles.size());
  for (std::size_t t = 0; t < scene.triangles.size(); ++t) atlas.uv[t] = scene.triangles[t].uv1;
  // Charts: triangles joined by an edge whose two ends have the same UVs on both sides.
  UnionFind sets(scene.triangles.size());
  const auto neighbours = weld_triangles(scene).neighbours;
  for (std::size_t t = 0; t < scene.triangles.size(); ++t)
    for (int k = 0; k < 3; ++k) {
      const int n = neighbours[t][k];
      if (n < 0) continue;
      const auto& a = scene.triangles[t];
      const auto& b = scene.triangles[n];
      int shared = 0;
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
          if (length(a.position[i] - b.position[j]) <= 1e-7 * scene.diagonal() &&
              std::abs(a.uv1[i].x - b.uv1[j].x) + std::abs(a.uv1[i].y - b.uv1[j].y) < 1e-7)
            ++shared;
      if (shared >= 2) sets.unite(static_cast<int>(t), n);
    }
  std::unordered_map<int, int> ids;
  atlas.chart.resize(scene.triangles.size());
  for (std::size_t t = 0; t < scene.triangles.size(); ++t)
    atlas.chart[t] = ids.emplace(sets.find(static_cast<int>(t)), static_cast<int>(ids.size())).first->second;
  atlas.chart_count = static_cast<int>(ids.size());
  return atlas;
}

// "meshes[M].primitives[P] is drawn by nodes A and B" for the first primitive that more than
// one node draws (and how many such there are), or empty.
std::string shared_instances(const Scene& scene) {
  std::map<std::pair<int, int>, std::set<int>> nodes;
  for (const Triangle& t : scene.triangles) nodes[{t.mesh, t.primitive}].insert(t.node);
  std::string first;
  int shared = 0;
  for (const auto& [primitive, drawn_by] : nodes) {
    if (drawn_by.size() < 2) continue;
    if (shared++ == 0)
      first = "meshes[" + std::to_string(primitive.first) + "].primitives[" + std::to_string(primitive.second) + "] is drawn by " +
              std::to_string(drawn_by.size()) + " nodes (nodes[" + std::to_string(*drawn_by.begin()) + "], nodes[" +
              std::to_string(*std::next(drawn_by.begin())) + "]" + (drawn_by.size() > 2 ? ", ..." : "") + ")";
  }
  if (shared > 1) first += " (and " + std::to_string(shared - 1) + " more primitives likewise)";
  return first;
}

}  // namespace

Atlas build_atlas(const Scene& scene, const Settings& settings, const SetupStop& stop) {
  const std::string instanced = scene.every_triangle_has_uv1 && settings.lightmap_uv != "generate" ? shared_instances(scene) : "";
  if (settings.lightmap_uv == "texcoord1") {
    if (!scene.every_triangle_has_uv1) {
      std::size_t missing = 0;
      const Triangle* first = nullptr;
      for (const Triangle& t : scene.triangles)
        if (!t.has_uv1 && ++missing == 1) first = &t;
      throw SettingsError("lightmap.uv", "texcoord1: " + std::to_string(missing) + " triangles have no TEXCOORD_1 (the first in meshes[" +
                                             std::to_string(first->mesh) + "].primitives[" + std::to_string(first->primitive) +
                                             "]); use auto or generate");
    }
    Atlas atlas = from_texcoord1(scene, settings);
    atlas.stretch = measure_stretch(scene, atlas);
    if (!instanced.empty())
      atlas.warnings.push_back(instanced + ": its instances share the texels of its TEXCOORD_1, so each shows the average of their "
                               "light; lightmap.uv=auto gives each instance its own charts");
    return atlas;
  }
  if (settings.lightmap_uv == "auto" && scene.every_triangle_has_uv1 && instanced.empty()) {
    Atlas atlas = from_texcoord1(scene, settings);
    atlas.stretch = measure_stretch(scene, atlas);
    return atlas;
  }

  Atlas atlas;
  if (!instanced.empty())
    atlas.warnings.push_back("the scene's TEXCOORD_1 is not used: " + instanced +
                             ", whose instances would share its texels; the atlas is generated so each has its own "
                             "(lightmap.uv=texcoord1 keeps the scene's, shared)");
  atlas.generated = true;
  atlas.resolution = settings.lightmap_resolution;
  // Charts under 64 texels at the density that would fill the atlas (some 25 at the density a
  // packing reaches) join their neighbours where they can: each costs the ring its lookups read.
  double surface = 0;
  for (const Triangle& t : scene.triangles) surface += t.area();
  const double min_chart_area = 64 * surface / (static_cast<double>(settings.lightmap_resolution) * settings.lightmap_resolution);
  const std::vector<UvChart> charts = make_uv_charts(scene, settings.lightmap_chart_angle_deg, min_chart_area, atlas.chart);
  atlas.chart_count = static_cast<int>(charts.size());
  const int res = settings.lightmap_resolution, pad = settings.lightmap_padding;
  std::optional<ChartPacking> packing;

  double density = settings.lightmap_texels_per_meter;
  if (density > 0) {
    packing = pack_charts(charts, density, res, pad, stop);
    if (!packing)
      throw SettingsError("lightmap.texels_per_meter",
                          std::to_string(density) + " texels per metre does not fit a " + std::to_string(res) +
                              "^2 atlas (lightmap.resolution); lower it or raise the resolution" +
                              fitting_resolution(charts, density, res, pad));
  } else {
    // The densest layout that fits, bisected to 1/2048 of "texels = area" (a fraction of a texel
    // on the largest chart) from a quarter of it (6% of the atlas covered), or from "every chart
    // one texel" where even that quarter does not fit.
    double hi = res / std::sqrt(surface), lo = hi / 4;
    packing = pack_charts(charts, lo, res, pad, stop);
    if (!packing) {
      lo = 1e-12;
      packing = pack_charts(charts, lo, res, pad, stop);
    }
    if (!packing)
      throw SettingsError("lightmap.resolution", std::to_string(charts.size()) + " charts cannot fit a " + std::to_string(res) +
                                                     "^2 atlas even at one texel each" + fitting_resolution(charts, lo, res, pad) +
                                                     "; or raise lightmap.chart_angle_deg (now " +
                                                     number_text(settings.lightmap_chart_angle_deg) + ") for fewer, larger charts");
    while (hi - lo > hi / 2048) {
      const double mid = 0.5 * (lo + hi);
      if (auto fits = pack_charts(charts, mid, res, pad, stop))
        lo = mid, packing = std::move(fits);
      else
        hi = mid;
    }
    density = lo;
  }
  atlas.texels_per_meter = density;

  atlas.uv.resize(scene.triangles.size());
  for (std::size_t c = 0; c < charts.size(); ++c) {
    const UvChart& chart = charts[c];
    const ChartPlacement& at = packing->placement[c];
    for (std::size_t m = 0; m < chart.triangles.size(); ++m)
      for (int k = 0; k < 3; ++k) {
        const Vec2 texel = chart_texel(chart, chart.corners[m][k], density, at.turned);
        atlas.uv[chart.triangles[m]][k] = {(at.x + texel.x) / res, (at.y + texel.y) / res};
      }
  }
  atlas.used_fraction = static_cast<double>(packing->taken_texels) / (static_cast<double>(res) * res);
  atlas.curved_charts = static_cast<int>(std::count_if(charts.begin(), charts.end(), [](const UvChart& c) { return c.curved; }));
  atlas.stretch = measure_stretch(scene, atlas);
  return atlas;
}

}  // namespace radbake
