#include "atlas.h"

#include <algorithm>
#include <cmath>
#include <iterator>
#include <map>
#include <numeric>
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

// Triangles sharing an edge, found by welding vertex positions (glTF meshes often split
// vertices for normals or UVs, so indices alone miss neighbours).
std::vector<std::array<int, 3>> edge_neighbours(const Scene& scene) {
  const double cell = std::max(scene.diagonal(), 1e-30) * 1e-7;
  struct Key {
    std::int64_t x, y, z;
    bool operator==(const Key&) const = default;
  };
  struct KeyHash {
    std::size_t operator()(const Key& k) const {
      const auto u = [](std::int64_t v) { return static_cast<std::uint64_t>(v); };
      return static_cast<std::size_t>(u(k.x) * 73856093u ^ u(k.y) * 19349663u ^ u(k.z) * 83492791u);
    }
  };
  std::unordered_map<Key, int, KeyHash> welded;
  auto weld = [&](Vec3 p) {
    const Key key{std::llround(p.x / cell), std::llround(p.y / cell), std::llround(p.z / cell)};
    return welded.emplace(key, static_cast<int>(welded.size())).first->second;
  };
  std::unordered_map<std::uint64_t, std::vector<std::pair<int, int>>> edges;  // edge -> (triangle, side)
  for (std::size_t t = 0; t < scene.triangles.size(); ++t) {
    std::array<int, 3> v;
    for (int k = 0; k < 3; ++k) v[k] = weld(scene.triangles[t].position[k]);
    for (int k = 0; k < 3; ++k) {
      const auto a = static_cast<std::uint64_t>(std::min(v[k], v[(k + 1) % 3]));
      const auto b = static_cast<std::uint64_t>(std::max(v[k], v[(k + 1) % 3]));
      edges[(a << 32) | b].push_back({static_cast<int>(t), k});
    }
  }
  std::vector<std::array<int, 3>> neighbours(scene.triangles.size(), {-1, -1, -1});
  for (const auto& [key, users] : edges) {
    if (users.size() != 2) continue;  // boundary or non-manifold edge: a chart border
    neighbours[users[0].first][users[0].second] = users[1].first;
    neighbours[users[1].first][users[1].second] = users[0].first;
  }
  return neighbours;
}

struct Chart {
  std::vector<int> triangles;
  Vec3 origin, axis_u, axis_v;  // planar projection frame, metres
  Vec2 lo, hi;                  // extent in the frame, metres
};

std::vector<Chart> make_charts(const Scene& scene, double max_angle_deg, std::vector<int>& chart_of) {
  const auto neighbours = edge_neighbours(scene);
  const double min_cos = std::cos(max_angle_deg * kPi / 180.0);
  chart_of.assign(scene.triangles.size(), -1);
  std::vector<Chart> charts;
  for (std::size_t seed = 0; seed < scene.triangles.size(); ++seed) {
    if (chart_of[seed] >= 0) continue;
    const int id = static_cast<int>(charts.size());
    Chart chart;
    const Vec3 seed_normal = scene.triangles[seed].normal();
    std::vector<int> stack = {static_cast<int>(seed)};
    chart_of[seed] = id;
    while (!stack.empty()) {
      const int t = stack.back();
      stack.pop_back();
      chart.triangles.push_back(t);
      for (int n : neighbours[t]) {
        // Compared with the seed, not the neighbour, so a curved surface cannot drift into one
        // chart whose planar projection would fold over itself.
        if (n >= 0 && chart_of[n] < 0 && dot(scene.triangles[n].normal(), seed_normal) >= min_cos) {
          chart_of[n] = id;
          stack.push_back(n);
        }
      }
    }
    // Frame: the area-weighted normal; u along whichever of the chart's longest edges gives the
    // smallest bounding rectangle (a quad's diagonal is its longest edge but a poor axis).
    Vec3 normal{};
    std::vector<std::pair<double, Vec3>> edges;
    for (int t : chart.triangles) {
      const Triangle& tri = scene.triangles[t];
      normal += tri.normal() * tri.area();
      for (int k = 0; k < 3; ++k) {
        const Vec3 e = tri.position[(k + 1) % 3] - tri.position[k];
        edges.push_back({length(e), e});
      }
    }
    normal = normalize(normal);
    const std::size_t candidates = std::min<std::size_t>(edges.size(), 48);
    std::partial_sort(edges.begin(), edges.begin() + static_cast<long>(candidates), edges.end(),
                      [](const auto& a, const auto& b) { return a.first > b.first; });
    Vec3 best_u{};
    double best_area = 1e300;
    for (std::size_t c = 0; c < candidates; ++c) {
      Vec3 u = edges[c].second - normal * dot(edges[c].second, normal);
      if (!(length(u) > 1e-9 * edges[c].first)) continue;
      u = normalize(u);
      const Vec3 v = cross(normal, u);
      double lo_u = 1e300, hi_u = -1e300, lo_v = 1e300, hi_v = -1e300;
      for (int t : chart.triangles)
        for (const Vec3& p : scene.triangles[t].position) {
          lo_u = std::min(lo_u, dot(p, u)), hi_u = std::max(hi_u, dot(p, u));
          lo_v = std::min(lo_v, dot(p, v)), hi_v = std::max(hi_v, dot(p, v));
        }
      const double area = (hi_u - lo_u) * (hi_v - lo_v);
      if (area < best_area * (1 - 1e-9)) best_area = area, best_u = u;
    }
    if (!(length(best_u) > 0)) {
      Vec3 b;
      orthonormal_basis(normal, best_u, b);
    }
    chart.axis_u = best_u;
    chart.axis_v = cross(normal, chart.axis_u);
    chart.origin = scene.triangles[chart.triangles[0]].position[0];
    chart.lo = {1e300, 1e300};
    chart.hi = {-1e300, -1e300};
    for (int t : chart.triangles)
      for (const Vec3& p : scene.triangles[t].position) {
        const Vec2 q{dot(p - chart.origin, chart.axis_u), dot(p - chart.origin, chart.axis_v)};
        chart.lo = {std::min(chart.lo.x, q.x), std::min(chart.lo.y, q.y)};
        chart.hi = {std::max(chart.hi.x, q.x), std::max(chart.hi.y, q.y)};
      }
    charts.push_back(std::move(chart));
  }
  return charts;
}

// Texels a chart side of `extent` metres takes: its length in texels, rounded up, plus one for the
// half texel of margin on either side. A side a hair over a whole number of texels (float vertices
// of a scaled scene: 0.25 mm x 12000 texels/m = 3.0000001) is not given a column of its own, so
// the atlas, and the answer, do not change with the scene's units (tests/stability/scale_test.cpp).
long chart_texels(double extent, double density) { return static_cast<long>(std::ceil(extent * density - 1e-4)) + 1; }

struct Placement {
  int x = 0, y = 0;
};

// Shelf packing, tallest first. Returns false when the charts do not fit.
bool pack(const std::vector<Chart>& charts, double density, int resolution, int padding,
          std::vector<Placement>& placement) {
  std::vector<int> order(charts.size());
  std::iota(order.begin(), order.end(), 0);
  auto size_of = [&](const Chart& c) {
    return std::pair{chart_texels(c.hi.x - c.lo.x, density), chart_texels(c.hi.y - c.lo.y, density)};
  };
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return size_of(charts[a]).second > size_of(charts[b]).second; });
  placement.assign(charts.size(), {});
  long x = padding, y = padding, shelf_height = 0;
  for (int i : order) {
    const auto [w, h] = size_of(charts[i]);
    if (x + w + padding > resolution) {
      x = padding;
      y += shelf_height + padding;
      shelf_height = 0;
    }
    if (x + w + padding > resolution || y + h + padding > resolution) return false;
    placement[i] = {static_cast<int>(x), static_cast<int>(y)};
    x += w + padding;
    shelf_height = std::max(shelf_height, h);
  }
  return true;
}

Atlas from_texcoord1(const Scene& scene, const Settings& settings) {
  Atlas atlas;
  atlas.resolution = settings.lightmap_resolution;
  atlas.uv.resize(scene.triangles.size());
  for (std::size_t t = 0; t < scene.triangles.size(); ++t) atlas.uv[t] = scene.triangles[t].uv1;
  // Charts: triangles joined by an edge whose two ends have the same UVs on both sides.
  UnionFind sets(scene.triangles.size());
  const auto neighbours = edge_neighbours(scene);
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

Atlas build_atlas(const Scene& scene, const Settings& settings) {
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
    if (!instanced.empty())
      atlas.warnings.push_back(instanced + ": its instances share the texels of its TEXCOORD_1, so each shows the average of their "
                               "light; lightmap.uv=auto gives each instance its own charts");
    return atlas;
  }
  if (settings.lightmap_uv == "auto" && scene.every_triangle_has_uv1 && instanced.empty()) return from_texcoord1(scene, settings);

  Atlas atlas;
  if (!instanced.empty())
    atlas.warnings.push_back("the scene's TEXCOORD_1 is not used: " + instanced +
                             ", whose instances would share its texels; the atlas is generated so each has its own "
                             "(lightmap.uv=texcoord1 keeps the scene's, shared)");
  atlas.generated = true;
  atlas.resolution = settings.lightmap_resolution;
  const std::vector<Chart> charts = make_charts(scene, settings.lightmap_chart_angle_deg, atlas.chart);
  atlas.chart_count = static_cast<int>(charts.size());
  const int res = settings.lightmap_resolution, pad = settings.lightmap_padding;
  std::vector<Placement> placement;

  double density = settings.lightmap_texels_per_meter;
  if (density > 0) {
    if (!pack(charts, density, res, pad, placement))
      throw SettingsError("lightmap.texels_per_meter",
                          std::to_string(density) + " texels per metre does not fit a " + std::to_string(res) +
                              "^2 atlas (lightmap.resolution); lower it or raise the resolution");
  } else {
    // The densest layout that fits: bisect between "every chart one texel" and "texels = area".
    double total_area = 0;
    for (const Triangle& t : scene.triangles) total_area += t.area();
    double lo = 0, hi = res / std::sqrt(total_area);
    if (!pack(charts, 1e-12, res, pad, placement))
      throw SettingsError("lightmap.resolution", std::to_string(charts.size()) + " charts cannot fit a " +
                                                     std::to_string(res) + "^2 atlas even at one texel each");
    for (int i = 0; i < 40; ++i) {
      const double mid = 0.5 * (lo + hi);
      (pack(charts, mid, res, pad, placement) ? lo : hi) = mid;
    }
    density = lo;
    pack(charts, density, res, pad, placement);
  }
  atlas.texels_per_meter = density;

  atlas.uv.resize(scene.triangles.size());
  double used = 0;
  for (std::size_t c = 0; c < charts.size(); ++c) {
    const Chart& chart = charts[c];
    used += static_cast<double>(chart_texels(chart.hi.x - chart.lo.x, density) * chart_texels(chart.hi.y - chart.lo.y, density));
    for (int t : chart.triangles)
      for (int k = 0; k < 3; ++k) {
        const Vec3 d = scene.triangles[t].position[k] - chart.origin;
        // Half a texel in from the placement corner keeps the chart clear of its padding.
        const double x = placement[c].x + 0.5 + (dot(d, chart.axis_u) - chart.lo.x) * density;
        const double y = placement[c].y + 0.5 + (dot(d, chart.axis_v) - chart.lo.y) * density;
        atlas.uv[t][k] = {x / res, y / res};
      }
  }
  atlas.used_fraction = used / (static_cast<double>(res) * res);
  return atlas;
}

}  // namespace radbake
