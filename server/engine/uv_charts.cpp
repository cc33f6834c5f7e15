#include "uv_charts.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <queue>
#include <unordered_map>
#include <unordered_set>

// One chart is small: Eigen's own OpenMP threads would cost more than they save.
#define EIGEN_DONT_PARALLELIZE
#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>

namespace radbake {

Welding weld_triangles(const Scene& scene) {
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
  Welding out;
  out.vertex.resize(scene.triangles.size());
  std::unordered_map<std::uint64_t, std::vector<std::pair<int, int>>> edges;  // edge -> (triangle, side)
  for (std::size_t t = 0; t < scene.triangles.size(); ++t) {
    std::array<int, 3>& v = out.vertex[t];
    for (int k = 0; k < 3; ++k) {
      const Vec3 p = scene.triangles[t].position[k];
      const Key key{std::llround(p.x / cell), std::llround(p.y / cell), std::llround(p.z / cell)};
      v[k] = welded.emplace(key, static_cast<int>(welded.size())).first->second;
    }
    for (int k = 0; k < 3; ++k) {
      const auto a = static_cast<std::uint64_t>(std::min(v[k], v[(k + 1) % 3]));
      const auto b = static_cast<std::uint64_t>(std::max(v[k], v[(k + 1) % 3]));
      edges[(a << 32) | b].push_back({static_cast<int>(t), k});
    }
  }
  out.vertex_count = static_cast<int>(welded.size());
  out.neighbours.assign(scene.triangles.size(), {-1, -1, -1});
  out.edge_uses.assign(scene.triangles.size(), {0, 0, 0});
  for (const auto& [key, users] : edges) {
    for (const auto& [t, k] : users) out.edge_uses[t][k] = static_cast<int>(users.size());
    if (users.size() != 2) continue;  // boundary or non-manifold edge: a chart border
    out.neighbours[users[0].first][users[0].second] = users[1].first;
    out.neighbours[users[1].first][users[1].second] = users[0].first;
  }
  return out;
}

namespace {

// Below this angle from its average normal a chart is flat: projected, not flattened.
constexpr double kFlatDeg = 0.5;

double cross2(Vec2 a, Vec2 b) { return a.x * b.y - a.y * b.x; }

// Cuts `members` into charts (see the header). `state` holds -1 for every scene triangle on entry
// and on return (the caller's scratch, so cutting a small chart again costs its own size).
std::vector<std::vector<int>> segment(const Scene& scene, const Welding& welding, const std::vector<int>& members, double max_angle_deg,
                                      std::vector<int>& state) {
  const double min_cos = std::cos(max_angle_deg * kPi / 180.0);
  constexpr int kFree = -2;
  for (int t : members) state[t] = kFree;
  std::vector<int> order = members;
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return scene.triangles[a].area() > scene.triangles[b].area(); });
  std::vector<std::vector<int>> charts;
  for (int seed : order) {
    if (state[seed] != kFree) continue;
    const int id = static_cast<int>(charts.size());
    std::vector<int>& chart = charts.emplace_back();
    Vec3 normal_sum{};
    // Closest to the chart's average normal first (the score is taken when the neighbour is met).
    std::priority_queue<std::pair<double, int>> frontier;
    frontier.push({1.0, seed});
    while (!frontier.empty()) {
      const int t = frontier.top().second;
      frontier.pop();
      if (state[t] != kFree) continue;
      const Triangle& tri = scene.triangles[t];
      const Vec3 n = tri.normal();
      if (!chart.empty() && dot(n, normalize(normal_sum)) < min_cos) continue;
      state[t] = id;
      chart.push_back(t);
      normal_sum += n * tri.area();
      const Vec3 average = normalize(normal_sum);
      for (int next : welding.neighbours[t])
        if (next >= 0 && state[next] == kFree) frontier.push({dot(scene.triangles[next].normal(), average), next});
    }
  }
  for (int t : members) state[t] = -1;
  return charts;
}

// Every corner's coordinates in the plane of the chart's average normal, u along whichever of
// the chart's longest edges gives the smallest bounding rectangle (a quad's diagonal is its
// longest edge but a poor axis), from its first triangle's first corner: the frame planar charts
// always had, so a scene of flat faces keeps its atlas.
void project(const Scene& scene, Vec3 normal, UvChart& chart) {
  std::vector<std::pair<double, Vec3>> edges;
  for (int t : chart.triangles) {
    const Triangle& tri = scene.triangles[t];
    for (int k = 0; k < 3; ++k) {
      const Vec3 e = tri.position[(k + 1) % 3] - tri.position[k];
      edges.push_back({length(e), e});
    }
  }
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
  const Vec3 axis_v = cross(normal, best_u);
  const Vec3 origin = scene.triangles[chart.triangles[0]].position[0];
  chart.corners.clear();
  chart.lo = {1e300, 1e300};
  chart.hi = {-1e300, -1e300};
  for (int t : chart.triangles) {
    std::array<Vec2, 3>& c = chart.corners.emplace_back();
    for (int k = 0; k < 3; ++k) {
      const Vec3 d = scene.triangles[t].position[k] - origin;
      c[k] = {dot(d, best_u), dot(d, axis_v)};
      chart.lo = {std::min(chart.lo.x, c[k].x), std::min(chart.lo.y, c[k].y)};
      chart.hi = {std::max(chart.hi.x, c[k].x), std::max(chart.hi.y, c[k].y)};
    }
  }
}

// Whether two of the chart's boundary edges cross or touch in the flat layout (other than at a
// vertex they share): a flattening without folds whose boundary does not cross itself lays no
// two triangles on one point, which the fold test alone does not show (a chart can wind over
// itself, or its slits open onto each other). Edges are bucketed in a grid of about their
// length, so the test is linear in the boundary.
bool boundary_crosses(const Welding& welding, const UvChart& chart, const std::unordered_map<int, int>& local, const std::vector<Vec2>& uv) {
  std::unordered_map<std::uint64_t, int> uses;  // welded edge -> triangles using it
  const auto key = [](int a, int b) { return (static_cast<std::uint64_t>(std::min(a, b)) << 32) | static_cast<std::uint32_t>(std::max(a, b)); };
  for (int t : chart.triangles)
    for (int k = 0; k < 3; ++k) ++uses[key(local.at(welding.vertex[t][k]), local.at(welding.vertex[t][(k + 1) % 3]))];
  std::vector<std::pair<int, int>> boundary;
  double total_length = 0;
  for (const auto& [edge, count] : uses)
    if (count != 2) {
      const int a = static_cast<int>(edge >> 32), b = static_cast<int>(edge & 0xffffffffu);
      boundary.push_back({a, b});
      total_length += std::hypot(uv[b].x - uv[a].x, uv[b].y - uv[a].y);
    }
  if (boundary.size() < 3) return false;
  std::sort(boundary.begin(), boundary.end());  // a deterministic order
  Vec2 lo{1e300, 1e300}, hi{-1e300, -1e300};
  for (const Vec2& q : uv) lo = {std::min(lo.x, q.x), std::min(lo.y, q.y)}, hi = {std::max(hi.x, q.x), std::max(hi.y, q.y)};
  const double cell = std::max(total_length / static_cast<double>(boundary.size()), 1e-12 * std::max(hi.x - lo.x, hi.y - lo.y));
  const long columns = std::min<long>(static_cast<long>((hi.x - lo.x) / cell) + 1, 4096);
  const long rows = std::min<long>(static_cast<long>((hi.y - lo.y) / cell) + 1, 4096);
  const double cell_x = (hi.x - lo.x) / static_cast<double>(columns) + 1e-300, cell_y = (hi.y - lo.y) / static_cast<double>(rows) + 1e-300;
  std::unordered_map<long, std::vector<int>> grid;
  const auto orient = [](Vec2 a, Vec2 b, Vec2 c) { return cross2(b - a, c - a); };
  const auto cross_or_touch = [&](const std::pair<int, int>& e, const std::pair<int, int>& f) {
    if (e.first == f.first || e.first == f.second || e.second == f.first || e.second == f.second) return false;
    const Vec2 p = uv[e.first], q = uv[e.second], r = uv[f.first], s = uv[f.second];
    const double o1 = orient(p, q, r), o2 = orient(p, q, s), o3 = orient(r, s, p), o4 = orient(r, s, q);
    if (o1 * o2 > 0 || o3 * o4 > 0) return false;
    if (o1 != 0 || o2 != 0 || o3 != 0 || o4 != 0) return true;
    // On one line: whether their extents meet.
    return std::max(std::min(p.x, q.x), std::min(r.x, s.x)) <= std::min(std::max(p.x, q.x), std::max(r.x, s.x)) &&
           std::max(std::min(p.y, q.y), std::min(r.y, s.y)) <= std::min(std::max(p.y, q.y), std::max(r.y, s.y));
  };
  for (std::size_t i = 0; i < boundary.size(); ++i) {
    const Vec2 p = uv[boundary[i].first], q = uv[boundary[i].second];
    const auto column_of = [&](double x) { return std::clamp(static_cast<long>((x - lo.x) / cell_x), 0L, columns - 1); };
    const auto row_of = [&](double y) { return std::clamp(static_cast<long>((y - lo.y) / cell_y), 0L, rows - 1); };
    for (long y = row_of(std::min(p.y, q.y)); y <= row_of(std::max(p.y, q.y)); ++y)
      for (long x = column_of(std::min(p.x, q.x)); x <= column_of(std::max(p.x, q.x)); ++x) {
        std::vector<int>& bucket = grid[y * columns + x];
        for (const int j : bucket)
          if (cross_or_touch(boundary[i], boundary[j])) return true;
        bucket.push_back(static_cast<int>(i));
      }
  }
  return false;
}

// LSCM: the flat coordinates that keep every triangle's angles best, in the least squares sense,
// two vertices far apart pinned. Returns false when it folds a triangle over, stretches more
// than 1% of the area outside [0.5, 2] of the chart's mean density, or lays its boundary across
// itself (two triangles on one point); on success the corners are
// scaled so the chart's flat area is its surface area.
bool flatten(const Scene& scene, const Welding& welding, UvChart& chart) {
  std::unordered_map<int, int> local;  // welded vertex -> unknown index
  std::vector<Vec3> position;
  for (int t : chart.triangles)
    for (int k = 0; k < 3; ++k)
      if (local.emplace(welding.vertex[t][k], static_cast<int>(position.size())).second) position.push_back(scene.triangles[t].position[k]);
  const int n = static_cast<int>(position.size());
  const auto farthest = [&](int from) {
    int best = from;
    for (int i = 0; i < n; ++i)
      if (length(position[i] - position[from]) > length(position[best] - position[from])) best = i;
    return best;
  };
  const int pin_b = farthest(0), pin_a = farthest(pin_b);
  if (pin_a == pin_b) return false;
  // Unknowns u_i, v_i at 2i, 2i + 1 with the pinned four moved to the right-hand side.
  std::vector<int> column(2 * static_cast<std::size_t>(n), -1);
  int free_count = 0;
  for (int i = 0; i < n; ++i)
    if (i != pin_a && i != pin_b) column[2 * i] = free_count++, column[2 * i + 1] = free_count++;
  std::array<double, 4> pinned{0, 0, length(position[pin_b] - position[pin_a]), 0};  // u_a, v_a, u_b, v_b
  const auto pinned_value = [&](int unknown) { return pinned[(unknown / 2 == pin_a ? 0 : 2) + unknown % 2]; };
  std::vector<Eigen::Triplet<double>> entries;
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(2 * static_cast<Eigen::Index>(chart.triangles.size()));
  for (std::size_t m = 0; m < chart.triangles.size(); ++m) {
    const Triangle& tri = scene.triangles[chart.triangles[m]];
    // The triangle in its own plane, counter-clockwise about its normal.
    const Vec3 x_axis = normalize(tri.position[1] - tri.position[0]), y_axis = cross(tri.normal(), x_axis);
    std::array<Vec2, 3> p;
    for (int k = 0; k < 3; ++k) p[k] = {dot(tri.position[k] - tri.position[0], x_axis), dot(tri.position[k] - tri.position[0], y_axis)};
    const double scale = 1 / std::sqrt(std::max(cross2(p[1] - p[0], p[2] - p[0]), 1e-300));
    for (int k = 0; k < 3; ++k) {
      // W_k = p_{k+2} - p_{k+1}: sum_k W_k (u_k + i v_k) vanishes for a similarity.
      const Vec2 w = (p[(k + 2) % 3] - p[(k + 1) % 3]) * scale;
      const int vertex = local.at(welding.vertex[chart.triangles[m]][k]);
      const auto row = static_cast<int>(2 * m);
      // Real part: w.x u - w.y v; imaginary part: w.y u + w.x v.
      const std::array<std::pair<int, double>, 4> terms = {
          std::pair{2 * vertex, w.x}, std::pair{2 * vertex + 1, -w.y}, std::pair{2 * vertex, w.y}, std::pair{2 * vertex + 1, w.x}};
      for (int j = 0; j < 4; ++j) {
        const int r = row + j / 2, unknown = terms[j].first;
        if (column[unknown] >= 0) entries.emplace_back(r, column[unknown], terms[j].second);
        else rhs[r] -= terms[j].second * pinned_value(unknown);
      }
    }
  }
  Eigen::SparseMatrix<double> a(static_cast<Eigen::Index>(rhs.size()), free_count);
  a.setFromTriplets(entries.begin(), entries.end());
  std::vector<Vec2> uv(static_cast<std::size_t>(n));
  uv[pin_a] = {pinned[0], pinned[1]};
  uv[pin_b] = {pinned[2], pinned[3]};
  if (free_count > 0) {
    const Eigen::SparseMatrix<double> normal_matrix = a.transpose() * a;
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(normal_matrix);
    if (solver.info() != Eigen::Success) return false;
    const Eigen::VectorXd x = solver.solve(a.transpose() * rhs);
    if (solver.info() != Eigen::Success || !x.allFinite()) return false;
    for (int i = 0; i < n; ++i)
      if (column[2 * i] >= 0) uv[i] = {x[column[2 * i]], x[column[2 * i + 1]]};
  }
  double flat_area = 0, surface_area = 0;
  std::vector<double> flat(chart.triangles.size());
  chart.corners.resize(chart.triangles.size());
  for (std::size_t m = 0; m < chart.triangles.size(); ++m) {
    for (int k = 0; k < 3; ++k) chart.corners[m][k] = uv[local.at(welding.vertex[chart.triangles[m]][k])];
    flat[m] = 0.5 * cross2(chart.corners[m][1] - chart.corners[m][0], chart.corners[m][2] - chart.corners[m][0]);
    flat_area += flat[m];
    surface_area += scene.triangles[chart.triangles[m]].area();
  }
  if (!(flat_area > 0) || !std::isfinite(flat_area)) return false;
  const double density = flat_area / surface_area;  // flat area per surface area, on average
  double stretched = 0;
  for (std::size_t m = 0; m < chart.triangles.size(); ++m) {
    const double area = scene.triangles[chart.triangles[m]].area();
    if (!(flat[m] > 1e-12 * flat_area)) return false;  // folded over (or collapsed)
    const double stretch = flat[m] / area / density;
    if (stretch < 0.5 || stretch > 2) stretched += area;
  }
  if (stretched > 0.01 * surface_area) return false;
  if (boundary_crosses(welding, chart, local, uv)) return false;
  const double to_metres = 1 / std::sqrt(density);
  for (auto& c : chart.corners)
    for (Vec2& q : c) q = q * to_metres;
  return true;
}

// Turns a flattened chart to the smallest bounding rectangle among its longest edges'
// directions, and records its extent.
void orient(UvChart& chart) {
  std::vector<std::pair<double, Vec2>> edges;
  for (const auto& c : chart.corners)
    for (int k = 0; k < 3; ++k) {
      const Vec2 e = c[(k + 1) % 3] - c[k];
      edges.push_back({std::hypot(e.x, e.y), e});
    }
  const std::size_t candidates = std::min<std::size_t>(edges.size(), 48);
  std::partial_sort(edges.begin(), edges.begin() + static_cast<long>(candidates), edges.end(),
                    [](const auto& a, const auto& b) { return a.first > b.first; });
  const auto extent = [&](Vec2 axis, Vec2& lo, Vec2& hi) {
    lo = {1e300, 1e300}, hi = {-1e300, -1e300};
    for (const auto& c : chart.corners)
      for (const Vec2& q : c) {
        const Vec2 r{q.x * axis.x + q.y * axis.y, -q.x * axis.y + q.y * axis.x};
        lo = {std::min(lo.x, r.x), std::min(lo.y, r.y)}, hi = {std::max(hi.x, r.x), std::max(hi.y, r.y)};
      }
  };
  Vec2 best{1, 0};
  double best_area = 1e300;
  for (std::size_t c = 0; c < candidates; ++c) {
    if (!(edges[c].first > 0)) continue;
    const Vec2 axis = edges[c].second * (1 / edges[c].first);
    Vec2 lo, hi;
    extent(axis, lo, hi);
    const double area = (hi.x - lo.x) * (hi.y - lo.y);
    if (area < best_area * (1 - 1e-9)) best_area = area, best = axis;
  }
  for (auto& c : chart.corners)
    for (Vec2& q : c) q = {q.x * best.x + q.y * best.y, -q.x * best.y + q.y * best.x};
  extent({1, 0}, chart.lo, chart.hi);
}

Vec3 average_normal(const Scene& scene, const std::vector<int>& triangles) {
  Vec3 sum{};
  for (int t : triangles) sum += scene.triangles[t].normal() * scene.triangles[t].area();
  return length(sum) > 0 ? normalize(sum) : scene.triangles[triangles[0]].normal();
}

// The chart of `triangles`: projected when flat, else flattened; cut again at half the angle
// when the flattening fails.
void add_chart(const Scene& scene, const Welding& welding, std::vector<int> triangles, double angle_deg, std::vector<int>& state,
               std::vector<UvChart>& out) {
  const Vec3 normal = average_normal(scene, triangles);
  double widest = 0;
  for (int t : triangles) widest = std::max(widest, std::acos(std::clamp(dot(scene.triangles[t].normal(), normal), -1.0, 1.0)));
  UvChart chart;
  chart.triangles = std::move(triangles);
  std::sort(chart.triangles.begin(), chart.triangles.end());
  // At the floor angle a chart is projected whatever it holds, so the cutting ends.
  if (widest * 180 / kPi <= kFlatDeg || chart.triangles.size() == 1 || angle_deg <= kFlatDeg) {
    project(scene, average_normal(scene, chart.triangles), chart);
    out.push_back(std::move(chart));
    return;
  }
  if (flatten(scene, welding, chart)) {
    chart.curved = true;
  } else {
    const double half = std::max(angle_deg / 2, kFlatDeg);
    for (std::vector<int>& piece : segment(scene, welding, chart.triangles, half, state))
      add_chart(scene, welding, std::move(piece), half, state, out);
    return;
  }
  orient(chart);
  out.push_back(std::move(chart));
}

// Small charts cost the atlas their padding and margins many times over: one smaller than
// `min_area` joins the neighbouring chart it shares the longest border with, when the two
// together keep every normal within kMergeDeg of their average (so the flattening still cannot
// need to fold). Smallest first; each result is the list of the pieces it joined, so a
// flattening that fails can fall back to them.
constexpr double kMergeDeg = 80;
constexpr std::size_t kTrialTriangles = 1000;
constexpr double kCreaseDeg = 45;

std::vector<std::vector<std::vector<int>>> merge_small(const Scene& scene, const Welding& welding, std::vector<std::vector<int>> pieces,
                                                       double min_area) {
  const std::size_t count = pieces.size();
  std::vector<int> owner(scene.triangles.size(), -1);
  for (std::size_t p = 0; p < count; ++p)
    for (int t : pieces[p]) owner[t] = static_cast<int>(p);
  std::vector<int> parent(count);
  std::iota(parent.begin(), parent.end(), 0);
  const auto find = [&](int c) {
    while (parent[c] != c) c = parent[c] = parent[parent[c]];
    return c;
  };
  std::vector<std::vector<int>> triangles = pieces;  // of each root
  std::vector<double> area(count, 0);
  std::vector<Vec3> normal_sum(count);
  for (std::size_t p = 0; p < count; ++p)
    for (int t : pieces[p]) area[p] += scene.triangles[t].area(), normal_sum[p] += scene.triangles[t].normal() * scene.triangles[t].area();
  const double min_cos = std::cos(kMergeDeg * kPi / 180), crease_cos = std::cos(kCreaseDeg * kPi / 180);
  // The roots `c` may join, longest shared border first: none across a crease sharper than
  // kCreaseDeg (a texel on it would light both faces as one), none that would pass
  // `most_triangles` together with c.
  const auto joinable = [&](int c, std::size_t most_triangles, bool across_creases) {
    std::unordered_map<int, double> border;  // neighbouring root -> shared edge length
    std::unordered_set<int> creased;
    for (int t : triangles[c])
      for (int k = 0; k < 3; ++k)
        if (const int n = welding.neighbours[t][k]; n >= 0)
          if (const int d = find(owner[n]); d != c) {
            if (dot(scene.triangles[t].normal(), scene.triangles[n].normal()) < crease_cos) creased.insert(d);
            border[d] += length(scene.triangles[t].position[(k + 1) % 3] - scene.triangles[t].position[k]);
          }
    std::vector<std::pair<double, int>> ranked;
    for (const auto& [d, shared] : border)
      if ((across_creases || !creased.contains(d)) && triangles[d].size() + triangles[c].size() <= most_triangles) ranked.push_back({shared, d});
    std::sort(ranked.rbegin(), ranked.rend());
    std::vector<int> out;
    for (const auto& entry : ranked) out.push_back(entry.second);
    return out;
  };
  using Entry = std::pair<double, int>;
  std::priority_queue<Entry, std::vector<Entry>, std::greater<>> smallest;
  for (std::size_t p = 0; p < count; ++p)
    if (area[p] < min_area) smallest.push({area[p], static_cast<int>(p)});
  while (!smallest.empty()) {
    const auto [a, c] = smallest.top();
    smallest.pop();
    if (find(c) != c || a != area[c]) continue;  // merged away, or grown since
    for (const int d : joinable(c, SIZE_MAX, false)) {
      const Vec3 average = normalize(normal_sum[c] + normal_sum[d]);
      const auto within = [&](int root) {
        return std::all_of(triangles[root].begin(), triangles[root].end(),
                           [&](int t) { return dot(scene.triangles[t].normal(), average) >= min_cos; });
      };
      if (!within(c) || !within(d)) continue;
      parent[c] = d;
      triangles[d].insert(triangles[d].end(), triangles[c].begin(), triangles[c].end());
      triangles[c].clear();
      area[d] += area[c], normal_sum[d] += normal_sum[c];
      if (area[d] < min_area) smallest.push({area[d], d});
      break;
    }
  }
  // What is still small may join a neighbour across any crease (a bolt's head and its shank, a
  // plate's rim and its face) when the two flatten within the stretch bounds without folding or
  // crossing their own boundary: tried, not assumed. A piece this small costs more atlas in its
  // own padding than the few texels on the crease lose by lighting both faces as one. Only with
  // neighbours of up to kTrialTriangles, since every try is a solve. Only under a quarter of
  // `min_area`, so a box's faces keep their own charts, each face its own texels.
  const double crease_area = min_area / 4;
  std::vector<Entry> rest;
  for (std::size_t p = 0; p < count; ++p)
    if (find(static_cast<int>(p)) == static_cast<int>(p) && area[p] < crease_area) rest.push_back({area[p], static_cast<int>(p)});
  std::sort(rest.begin(), rest.end());
  for (const auto& [ignored, c] : rest) {
    if (find(c) != c || area[c] >= crease_area) continue;
    std::vector<int> candidates = joinable(c, kTrialTriangles, true);
    if (candidates.size() > 3) candidates.resize(3);
    for (const int d : candidates) {
      UvChart trial;
      trial.triangles = triangles[d];
      trial.triangles.insert(trial.triangles.end(), triangles[c].begin(), triangles[c].end());
      if (!flatten(scene, welding, trial)) continue;
      parent[c] = d;
      triangles[d] = std::move(trial.triangles);
      triangles[c].clear();
      area[d] += area[c], normal_sum[d] += normal_sum[c];
      break;
    }
  }
  std::unordered_map<int, std::size_t> slot;
  std::vector<std::vector<std::vector<int>>> merged;
  for (std::size_t p = 0; p < count; ++p) {
    const int root = find(static_cast<int>(p));
    auto [it, fresh] = slot.emplace(root, merged.size());
    if (fresh) merged.emplace_back();
    merged[it->second].push_back(std::move(pieces[p]));
  }
  return merged;
}

}  // namespace

std::vector<UvChart> make_uv_charts(const Scene& scene, double max_angle_deg, double min_chart_area, std::vector<int>& chart_of) {
  const Welding welding = weld_triangles(scene);
  std::vector<int> state(scene.triangles.size(), -1), all(scene.triangles.size());
  std::iota(all.begin(), all.end(), 0);
  std::vector<UvChart> charts;
  const double angle = std::max(max_angle_deg, kFlatDeg);
  for (std::vector<std::vector<int>>& group : merge_small(scene, welding, segment(scene, welding, all, angle, state), min_chart_area)) {
    if (group.size() > 1) {
      // Joined small pieces: one chart if it flattens, else each piece on its own.
      UvChart joined;
      for (const std::vector<int>& piece : group) joined.triangles.insert(joined.triangles.end(), piece.begin(), piece.end());
      if (flatten(scene, welding, joined)) {
        joined.curved = true;
        orient(joined);
        charts.push_back(std::move(joined));
        continue;
      }
    }
    for (std::vector<int>& piece : group) add_chart(scene, welding, std::move(piece), angle, state, charts);
  }
  // In the order of their first triangles, as planar charts always were: a packing's order.
  std::sort(charts.begin(), charts.end(), [](const UvChart& a, const UvChart& b) {
    return *std::min_element(a.triangles.begin(), a.triangles.end()) < *std::min_element(b.triangles.begin(), b.triangles.end());
  });
  chart_of.assign(scene.triangles.size(), -1);
  for (std::size_t c = 0; c < charts.size(); ++c)
    for (int t : charts[c].triangles) chart_of[t] = static_cast<int>(c);
  return charts;
}

}  // namespace radbake
