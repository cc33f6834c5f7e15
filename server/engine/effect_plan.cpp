#include "effect_plan.h"

#include <algorithm>
#include <array>
#include <climits>
#include <cmath>
#include <map>
#include <numeric>
#include <string>
#include <tuple>

#include <nlohmann/json.hpp>

#include "ray_scene.h"
#include "solver.h"
#include "uv_charts.h"

namespace radbake {
namespace {

std::string describe(const Vec3& v) {
  char text[96];
  std::snprintf(text, sizeof text, "(%.4g, %.4g, %.4g)", v.x, v.y, v.z);
  return text;
}

std::string which_triangle(const Scene& scene, std::size_t t) {
  const Triangle& tri = scene.triangles[t];
  return "triangle " + std::to_string(t) + " (glTF mesh " + std::to_string(tri.mesh) + ", primitive " + std::to_string(tri.primitive) + ")";
}

// How a forced switch reads in the decision.
EffectDecision forced(const char* name, EffectSwitch value, const char* key) {
  const bool on = value == EffectSwitch::on;
  return {name, on, std::string(key) + "=" + (on ? "on" : "off") + " in the job"};
}

// The convexity test behind the visibility rule. No surface can come between two others when
// every triangle lies in a plane that has the whole scene on one side of it (or in it): then all
// the surfaces lie on the boundary of one convex set, and a segment between two points of that
// boundary runs inside the set and crosses no face. Point and spot lights must be inside the set
// too (a light outside could be shadowed by the near side); a directional light only over a
// flat scene, whose convex set is a half-space.
struct Convexity {
  bool convex = false;
  bool flat = false;        // every triangle in one plane
  bool watertight = false;  // every edge shared by exactly two triangles
  std::string reason;
};

Convexity test_convexity(const Scene& scene) {
  Convexity out;
  const double eps = 1e-6 * std::max(scene.diagonal(), 1e-30);
  const auto both_sides_of = [&](const Triangle& plane_of) {
    const Vec3 n = plane_of.normal();
    const double d = dot(n, plane_of.position[0]);
    bool below = false, above = false;
    for (const Triangle& t : scene.triangles)
      for (const Vec3& p : t.position) {
        const double s = dot(n, p) - d;
        below = below || s < -eps, above = above || s > eps;
        if (below && above) return true;
      }
    return false;
  };
  // Most scenes are not convex and show it at their first planes: a few are tested before the
  // tables of distinct vertices and planes are built.
  for (std::size_t t = 0; t < std::min<std::size_t>(scene.triangles.size(), 16); ++t)
    if (both_sides_of(scene.triangles[t])) {
      out.reason = which_triangle(scene, t) + " has surfaces on both sides of its plane, so surfaces can shadow others";
      return out;
    }
  // Distinct vertices and planes: a mesh's shared vertices and a wall's coplanar triangles are
  // tested once.
  const auto grid = [&](double v) { return std::llround(v / eps); };
  std::map<std::tuple<long long, long long, long long>, Vec3> vertices;
  struct Plane {
    Vec3 n;
    double d;
    std::size_t triangle;
  };
  std::map<std::tuple<long long, long long, long long, long long>, Plane> planes;
  std::map<std::pair<std::tuple<long long, long long, long long>, std::tuple<long long, long long, long long>>, int> edges;
  for (std::size_t t = 0; t < scene.triangles.size(); ++t) {
    const Triangle& tri = scene.triangles[t];
    std::array<std::tuple<long long, long long, long long>, 3> keys;
    for (int k = 0; k < 3; ++k) {
      const Vec3 p = tri.position[k];
      keys[k] = {grid(p.x), grid(p.y), grid(p.z)};
      vertices.emplace(keys[k], p);
    }
    for (int k = 0; k < 3; ++k) {
      auto a = keys[k], b = keys[(k + 1) % 3];
      if (b < a) std::swap(a, b);
      ++edges[{a, b}];
    }
    const Vec3 n = tri.normal();
    const double d = dot(n, tri.position[0]);
    // Planes one millionth apart in normal or offset are the same plane.
    const auto q = [](double v) { return std::llround(v * 1e6); };
    planes.emplace(std::make_tuple(q(n.x), q(n.y), q(n.z), grid(d)), Plane{n, d, t});
  }
  const double tests = static_cast<double>(planes.size()) * static_cast<double>(vertices.size() + scene.lights.size());
  if (tests > kConvexityTestBudget) {
    out.reason = "the convexity test would take " + std::to_string(planes.size()) + " planes x " + std::to_string(vertices.size()) +
                 " vertices, over its budget of " + std::to_string(static_cast<long long>(kConvexityTestBudget)) + " tests";
    return out;
  }
  out.flat = true;
  for (const auto& [key, plane] : planes) {
    double lowest = 0, highest = 0;
    for (const auto& [vkey, p] : vertices) {
      const double s = dot(plane.n, p) - plane.d;
      lowest = std::min(lowest, s), highest = std::max(highest, s);
      if (lowest < -eps && highest > eps) break;
    }
    if (lowest < -eps && highest > eps) {
      out.reason = which_triangle(scene, plane.triangle) + " has surfaces on both sides of its plane, so surfaces can shadow others";
      return out;
    }
    const int side = highest > eps ? 1 : (lowest < -eps ? -1 : 0);
    if (side != 0) out.flat = false;
    // In the plane (side 0) everything lies on it: every light sees it from one side.
    for (std::size_t l = 0; side != 0 && l < scene.lights.size(); ++l) {
      const Light& light = scene.lights[l];
      const bool inside = light.type == Light::Type::directional ? false : side * (dot(plane.n, light.position) - plane.d) >= -eps;
      if (!inside) {
        out.reason = "light " + std::to_string(l) + " ('" + light.name + "') lies outside the convex surface the scene forms" +
                     (light.type == Light::Type::directional ? " (a directional light is only unshadowed over a flat scene)"
                                                               : " at " + describe(light.position)) +
                     ", so the surface can shadow it";
        return out;
      }
    }
  }
  out.convex = true;
  out.watertight = !edges.empty() && std::all_of(edges.begin(), edges.end(), [](const auto& e) { return e.second == 2; });
  return out;
}

// The receivers rule's pair test: can source element i send light to element j? It is the test
// the solvers' form factors make at the two elements' centres (receivers.comp.glsl and the
// reference's shoot_element): j lies in front of a face of i, and i in front of a face of j.
// Where it fails the factor is zero. A patch shooter's centre and normal are means over its
// members; within a planar chart the test holds for the mean as well, so a source in a curved
// chart is trusted only on the receiver's side, which is linear in the centre. Distances within
// `tolerance` of a plane count as in front, so rounding keeps a pair rather than dropping it,
// unless each lies in the plane of the other.
struct Receivability {
  const Elements& elements;
  double tolerance;
  std::vector<std::uint8_t> curved_chart;  // per chart

  Receivability(const Elements& e, double tol) : elements(e), tolerance(tol) {
    std::uint32_t charts = 0;
    for (std::uint32_t c : e.chart) charts = std::max(charts, c + 1);
    curved_chart.assign(charts, 0);
    std::vector<Vec3> first(charts);
    std::vector<std::uint8_t> seen(charts, 0);
    for (std::size_t i = 0; i < e.size(); ++i) {
      const std::uint32_t c = e.chart[i];
      const Vec3 n = e.normal(i);
      if (!seen[c]) seen[c] = 1, first[c] = n;
      else if (length(n - first[c]) > 1e-5) curved_chart[c] = 1;
    }
  }

  // How far `to` lies in front of the face with normal n at `from` (either face when two-sided).
  static double in_front(Vec3 n, bool two_sided, Vec3 from, Vec3 to) {
    const double s = dot(n, to - from);
    return two_sided ? std::abs(s) : s;
  }
  bool faces(Vec3 n, bool two_sided, Vec3 from, Vec3 to) const { return in_front(n, two_sided, from, to) > -tolerance; }
  // Both within the tolerance of the other's plane (coplanar texels) sends nothing worth
  // keeping: the factor goes with the product of the two cosines.
  bool reaches(std::size_t i, std::size_t j) const {
    if (i == j) return false;
    const Vec3 pi = elements.position(i), pj = elements.position(j);
    const double towards_i = in_front(elements.normal(j), elements.two_sided[j] != 0, pj, pi);
    const double towards_j = curved_chart[elements.chart[i]] ? HUGE_VAL : in_front(elements.normal(i), elements.two_sided[i] != 0, pi, pj);
    return towards_i > -tolerance && towards_j > -tolerance && std::max(towards_i, towards_j) > tolerance;
  }
  bool lit_by(const Light& light, std::size_t j) const {
    const Vec3 pj = elements.position(j), nj = elements.normal(j);
    const bool two_sided = elements.two_sided[j] != 0;
    if (light.type == Light::Type::directional) return two_sided || dot(nj, light.direction * -1.0) > -1e-6;
    if (!faces(nj, two_sided, pj, light.position)) return false;
    if (light.type != Light::Type::spot) return true;
    const Vec3 d = pj - light.position;
    return dot(light.direction, d) > (std::cos(light.outer_cone) - 1e-6) * length(d);
  }
};

// Which elements can receive light and which emitters reach anything; false when the tests ran
// over kReceiverTestBudget (then nothing is left out).
bool decide_receivers(const Scene& scene, const Elements& elements, bool interreflection, EffectPlan& plan, std::size_t& left_out) {
  const std::size_t n = elements.size();
  const Receivability test(elements, 1e-6 * std::max(scene.diagonal(), 1e-30));
  std::vector<std::uint32_t> sources;  // what can send light: emitters, and with bounces anything that reflects
  std::vector<std::uint8_t> emits(n, 0);
  for (std::size_t i = 0; i < n; ++i) {
    emits[i] = channel_sum(elements.emission(i)) > 0;
    if (emits[i] || (interreflection && channel_sum(elements.reflectance(i)) > 0)) sources.push_back(static_cast<std::uint32_t>(i));
  }
  std::vector<const Light*> lights;
  for (const Light& light : scene.lights)
    if (channel_sum(light.intensity) > 0) lights.push_back(&light);
  double tests = 0;
  std::vector<std::uint8_t> receives(n, 0);
  left_out = 0;
  for (std::size_t j = 0; j < n; ++j) {
    bool lit = false;
    for (const Light* light : lights)
      if ((lit = test.lit_by(*light, j))) break;
    for (std::size_t k = 0; !lit && k < sources.size(); ++k) lit = test.reaches(sources[k], j);
    tests += double(lights.size() + sources.size());
    if (tests > kReceiverTestBudget) return false;
    receives[j] = lit;
    left_out += !lit;
  }
  std::vector<std::uint32_t> unreaching;
  for (std::size_t i = 0; i < n; ++i) {
    if (!emits[i]) continue;
    bool reaches = false;
    std::size_t j = 0;
    for (; !reaches && j < n; ++j) reaches = test.reaches(i, j);
    tests += double(j);
    if (tests > kReceiverTestBudget) return false;
    if (!reaches) unreaching.push_back(static_cast<std::uint32_t>(i));
  }
  if (left_out > 0) plan.receives = std::move(receives);
  plan.unreaching_emitters = std::move(unreaching);
  return true;
}

// The first half of a Fibonacci sphere: directions spread evenly over the hemisphere around +z,
// fixed, so a plan is the same every time.
std::vector<Vec3> hemisphere_directions(int count) {
  std::vector<Vec3> out;
  for (int k = 0; k < count; ++k) out.push_back(fibonacci_direction(k, 2 * count));
  return out;
}

// Winding numbers, for the backs-inside-solids rule. A solid's faces face out, so a ray that
// leaves one crosses a face from behind (+1) and one that enters crosses it from the front (-1);
// summed along a ray to infinity that gives the winding number of the ray's start: 1 inside one
// solid, 0 outside all, and -1 inside a room whose walls face in (from where a prop in it has 0
// inside). Solids touching face to face (a wall standing on a floor slab) count right, since
// RayScene::crossed lists every coincident face. Light can reach a point only from a region of
// the same winding as a source or lower, so a back face whose winding is above every source's
// is inside solid material. The winding is counted twice: over every face, and over closed
// surfaces' only (closed_triangles below), and a back is inside when either count says so. An
// open surface bounds no solid, and a ground plane under a prop made every ray that crossed it
// downwards count -1, so the backs inside a cube or a sphere standing on it counted as outside
// wherever their rays went down; but a CAD solid with a crack is open too, and its inside is
// found only by counting every face (docs/effects.md "Backs inside solids").
struct Winding {
  const Scene& scene;
  RayScene rays;
  double offset;
  std::vector<std::uint8_t> closed;  // per triangle: 1 where the surface it belongs to is closed
  std::vector<Vec3> directions = hemisphere_directions(16);

  explicit Winding(const Scene& s) : scene(s), rays(s), offset(surface_offset(s)), closed(closed_triangles(s)) {}

  // Per set of triangles joined by welded edges (whatever mesh or node each came from: a box
  // may be six quads), closed where every welded edge is shared by an even number of them; a
  // boundary edge has one. Touching solids may share edges (slabs of a room meeting: four
  // triangles on one edge), and stay closed.
  static std::vector<std::uint8_t> closed_triangles(const Scene& s) {
    const Welding welding = weld_triangles(s);
    const std::size_t n = s.triangles.size();
    std::vector<std::tuple<int, int, int>> edges;  // (welded a < b, triangle), once per triangle using it
    edges.reserve(3 * n);
    for (std::size_t t = 0; t < n; ++t)
      for (int k = 0; k < 3; ++k) {
        const int a = welding.vertex[t][k], b = welding.vertex[t][(k + 1) % 3];
        if (a != b) edges.emplace_back(std::min(a, b), std::max(a, b), static_cast<int>(t));
      }
    std::sort(edges.begin(), edges.end());
    std::vector<int> parent(n);
    std::iota(parent.begin(), parent.end(), 0);
    const auto root = [&](int t) {
      while (parent[t] != t) t = parent[t] = parent[parent[t]];
      return t;
    };
    std::vector<int> odd;  // a triangle on each edge with an odd count
    for (std::size_t e = 0; e < edges.size();) {
      std::size_t end = e;
      while (end < edges.size() && std::get<0>(edges[end]) == std::get<0>(edges[e]) && std::get<1>(edges[end]) == std::get<1>(edges[e])) {
        parent[root(std::get<2>(edges[end]))] = root(std::get<2>(edges[e]));
        ++end;
      }
      if ((end - e) % 2 != 0) odd.push_back(std::get<2>(edges[e]));
      e = end;
    }
    std::vector<std::uint8_t> open(n, 0), out(n, 0);
    for (const int t : odd) open[root(t)] = 1;
    for (std::size_t t = 0; t < n; ++t) out[t] = !open[root(static_cast<int>(t))];
    return out;
  }

  // Along 16 rays over `n`'s hemisphere (32 over the sphere), sorted ascending, twice: [0]
  // counting every face, [1] only closed surfaces' (`closed`). On an open mesh the rays may
  // disagree; the callers take the second lowest or highest, so one ray slipping through a seam
  // by rounding changes nothing.
  std::array<std::vector<int>, 2> along_rays(Vec3 p, Vec3 n, bool whole_sphere) const {
    const Vec3 helper = std::abs(n.x) < 0.9 ? Vec3{1, 0, 0} : Vec3{0, 1, 0};
    const Vec3 u = normalize(cross(helper, n)), v = cross(n, u);
    std::array<std::vector<int>, 2> out;
    for (int side = 0; side < (whole_sphere ? 2 : 1); ++side)
      for (const Vec3& d : directions) {
        const Vec3 w = u * d.x + v * d.y + n * (side == 0 ? d.z : -d.z);
        int every = 0, closed_only = 0;
        for (int t : rays.crossed(p, w, offset)) {
          const int step = dot(scene.triangles[t].normal(), w) > 0 ? 1 : -1;
          every += step;
          if (closed[t]) closed_only += step;
        }
        out[0].push_back(every), out[1].push_back(closed_only);
      }
    for (auto& o : out) std::sort(o.begin(), o.end());
    return out;
  }

  // A face of triangle t, from three points well inside it (a texel's centroid may sit a fraction
  // of a millimetre from a solid's edge, where rays slip through the seam), both ways of
  // counting. Its back: what at least 15 of each point's 16 rays reach, the least over the points
  // (how surely inside); its front, a source's: what at most one ray exceeds, the most over the points.
  std::array<int, 2> face(const Triangle& tri, bool back) const {
    const bool low = back;
    const Vec3 n = tri.normal() * (back ? -1.0 : 1.0);
    std::array<int, 2> result = {low ? INT_MAX : INT_MIN, low ? INT_MAX : INT_MIN};
    for (int k = 0; k < 3; ++k) {
      const Vec3 p = tri.position[k] * (4.0 / 6) + tri.position[(k + 1) % 3] * (1.0 / 6) + tri.position[(k + 2) % 3] * (1.0 / 6);
      const auto w = along_rays(p, n, false);
      for (int m = 0; m < 2; ++m) result[m] = low ? std::min(result[m], w[m][1]) : std::max(result[m], w[m][w[m].size() - 2]);
    }
    return result;
  }
};

// The back faces of two-sided texels inside closed solids (a wall slab's faces, a closed prop's,
// exported doubleSided): their winding is above every source's, so no light reaches them. Left
// out of the receivers, and their emission never shot, they stop the leaks a visibility map's
// pixels let in at a solid's edges from lighting the inside, which then took the chart residual
// most of a bake to settle (docs/effects.md "Backs inside solids"). A room built as a cube with
// its normals out and a lamp inside keeps its backs: the lamp's winding is theirs. Returns how
// many were left out; `level` says the sources' winding.
std::size_t leave_out_enclosed_backs(const Scene& scene, const Elements& elements, EffectPlan& plan, std::string& level) {
  const std::size_t n = elements.size();
  if (elements.back_count() == 0) return 0;
  const Winding winding(scene);
  // The sources' level, each way of counting: directional lights (and the environment) shine
  // from infinity, winding 0.
  std::array<int, 2> sources = {INT_MIN, INT_MIN};
  for (const Light& light : scene.lights) {
    if (!(channel_sum(light.intensity) > 0)) continue;
    if (light.type == Light::Type::directional) {
      for (int& source : sources) source = std::max(source, 0);
      continue;
    }
    const auto w = winding.along_rays(light.position, {0, 0, 1}, true);
    for (int m = 0; m < 2; ++m) sources[m] = std::max(sources[m], w[m].end()[-2]);
  }
  // Per triangle and face: the backs' low windings and the emitting fronts' high ones, marked
  // needed, then traced in parallel.
  constexpr int kUnneeded = INT_MIN, kNeeded = INT_MIN + 1;
  std::vector<std::array<std::array<int, 2>, 2>> face(scene.triangles.size(), {{{kUnneeded, kUnneeded}, {kUnneeded, kUnneeded}}});
  for (std::size_t i = 0; i < n; ++i)
    if (elements.back[i] || channel_sum(elements.emission(i)) > 0) face[elements.triangle[i]][elements.back[i] ? 1 : 0] = {kNeeded, kNeeded};
  const auto triangles = static_cast<std::ptrdiff_t>(scene.triangles.size());
#pragma omp parallel for schedule(dynamic, 256)
  for (std::ptrdiff_t t = 0; t < triangles; ++t)
    for (int side = 0; side < 2; ++side)
      if (face[t][side][0] == kNeeded) face[t][side] = winding.face(scene.triangles[t], side == 1);
  for (std::size_t i = 0; i < n; ++i)
    if (!elements.back[i] && channel_sum(elements.emission(i)) > 0)
      for (int m = 0; m < 2; ++m) sources[m] = std::max(sources[m], face[elements.triangle[i]][0][m]);
  // Emitting backs are not sources here: a lamp modelled as a closed doubleSided mesh sends its
  // inside's light nowhere, and counting it would keep every back at its winding. Only when
  // nothing else shines are they all there is, and every back is kept.
  if (sources[0] == INT_MIN) return 0;
  level = std::to_string(sources[0]) + (sources[1] != sources[0] ? ", or " + std::to_string(sources[1]) + " counting closed surfaces only" : "");
  const auto enclosed = [&](std::size_t t) {
    return face[t][1][0] != kUnneeded && (face[t][1][0] > sources[0] || face[t][1][1] > sources[1]);
  };
  std::size_t left_out = 0;
  if (plan.receives.empty()) plan.receives.assign(n, 1);
  std::vector<std::uint8_t> unreaching(n, 0);
  for (std::uint32_t i : plan.unreaching_emitters) unreaching[i] = 1;
  for (std::size_t i = 0; i < n; ++i) {
    if (!elements.back[i] || !enclosed(elements.triangle[i])) continue;
    left_out += plan.receives[i];
    plan.receives[i] = 0;
    if (channel_sum(elements.emission(i)) > 0 && !unreaching[i]) plan.unreaching_emitters.push_back(static_cast<std::uint32_t>(i));
  }
  std::sort(plan.unreaching_emitters.begin(), plan.unreaching_emitters.end());
  if (left_out > 0) {
    plan.enclosed_backs.assign(scene.triangles.size(), 0);
    for (std::size_t t = 0; t < scene.triangles.size(); ++t) plan.enclosed_backs[t] = enclosed(t);
  }
  if (left_out == 0 && std::count(plan.receives.begin(), plan.receives.end(), 1) == static_cast<std::ptrdiff_t>(n)) plan.receives.clear();
  return left_out;
}

}  // namespace

EffectPlan simulate_everything() {
  EffectPlan plan;
  for (const char* name : {"light", "visibility", "interreflection", "colour", "receivers"})
    plan.decisions.push_back({name, true, "no effect plan"});
  return plan;
}

EffectPlan plan_effects(const Scene& scene, const Elements& elements, const Settings& settings) {
  EffectPlan plan;
  const std::size_t n = elements.size();

  // Light: something must emit.
  std::size_t emitters = 0, reflective = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3 e = elements.emission(i), rho = elements.reflectance(i);
    if (e.x > 0 || e.y > 0 || e.z > 0) ++emitters;
    if (rho.x > 0 || rho.y > 0 || rho.z > 0) ++reflective;
  }
  std::size_t lights = 0;
  for (const Light& light : scene.lights) {
    if (light.intensity.x > 0 || light.intensity.y > 0 || light.intensity.z > 0) ++lights;
  }
  if (settings.effects_light != EffectSwitch::automatic) {
    plan.light = settings.effects_light == EffectSwitch::on;
    plan.decisions.push_back(forced("light", settings.effects_light, "effects.light"));
  } else {
    plan.light = emitters + lights > 0;
    plan.decisions.push_back({"light", plan.light,
                              plan.light ? std::to_string(emitters) + " emitting texels and " + std::to_string(lights) + " lights"
                                         : "no surface emits and no light shines: the lightmap is zero"});
  }

  // Visibility: skipped when no surface can come between two others.
  if (settings.effects_visibility != EffectSwitch::automatic) {
    plan.visibility = settings.effects_visibility == EffectSwitch::on;
    plan.decisions.push_back(forced("visibility", settings.effects_visibility, "effects.visibility"));
  } else if (!plan.light) {
    plan.visibility = false;
    plan.decisions.push_back({"visibility", false, "nothing to light"});
  } else {
    const Convexity c = test_convexity(scene);
    if (!c.convex) {
      plan.decisions.push_back({"visibility", true, c.reason});
    } else if (c.flat) {
      plan.visibility = false;
      plan.decisions.push_back({"visibility", false, "every surface lies in one plane: nothing can shadow anything"});
    } else if (c.watertight) {
      plan.visibility = false;
      plan.shots_closed = true;
      plan.decisions.push_back({"visibility", false,
                                "the surfaces enclose one convex, watertight volume with every light inside: nothing can shadow "
                                "anything, and every shot's hemisphere is closed"});
    } else {
      // Convex but open (a box without a lid): the maps still tell which shots are closed, which
      // per-shot conservation needs (docs/gpu.md "Conservation").
      plan.visibility = settings.solver_normalize_shots;
      plan.decisions.push_back({"visibility", plan.visibility,
                                plan.visibility ? "the surfaces are convex but not watertight: the visibility maps still decide "
                                                  "which shots are closed (solver.normalize_shots)"
                                                : "the surfaces are convex: nothing can shadow anything"});
    }
  }

  // Interreflection: light is only reflected onward by something that reflects.
  if (settings.effects_interreflection != EffectSwitch::automatic) {
    plan.interreflection = settings.effects_interreflection == EffectSwitch::on;
    plan.decisions.push_back(forced("interreflection", settings.effects_interreflection, "effects.interreflection"));
  } else {
    plan.interreflection = plan.light && reflective > 0;
    plan.decisions.push_back({"interreflection", plan.interreflection,
                              !plan.light           ? "nothing to light"
                              : plan.interreflection ? std::to_string(reflective) + " texels reflect light"
                                                     : "every reflectance is zero: emitters and lights shoot once"});
  }

  // Colour: three equal channels are one sum computed three times.
  if (settings.effects_colour != EffectSwitch::automatic) {
    plan.decisions.push_back(forced("colour", settings.effects_colour, "effects.colour"));
  } else if (!plan.light) {
    plan.colour = false;
    plan.decisions.push_back({"colour", false, "nothing to light"});
  } else {
    const auto grey = [](Vec3 c) { return c.x == c.y && c.y == c.z; };
    std::string coloured;
    for (std::size_t i = 0; i < n && coloured.empty(); ++i) {
      if (!grey(elements.reflectance(i)))
        coloured = "the reflectance of texel " + std::to_string(i) + " on " + which_triangle(scene, elements.triangle[i]) + " is " +
                   describe(elements.reflectance(i));
      else if (!grey(elements.emission(i)))
        coloured = "the emission of texel " + std::to_string(i) + " on " + which_triangle(scene, elements.triangle[i]) + " is " +
                   describe(elements.emission(i));
    }
    for (std::size_t l = 0; l < scene.lights.size() && coloured.empty(); ++l)
      if (!grey(scene.lights[l].intensity))
        coloured = "light " + std::to_string(l) + " ('" + scene.lights[l].name + "') has the colour " + describe(scene.lights[l].intensity);
    plan.colour = !coloured.empty();
    plan.decisions.push_back({"colour", plan.colour,
                              plan.colour ? coloured + ": three channels"
                                          : "every reflectance, emission and light is grey: one channel is solved and copied to three"});
  }

  // Receivers: elements no source can reach, and emitters that reach nothing.
  if (settings.effects_receivers != EffectSwitch::automatic) {
    plan.decisions.push_back(forced("receivers", settings.effects_receivers, "effects.receivers"));
  } else if (!plan.light) {
    plan.decisions.push_back({"receivers", false, "nothing to light"});
  } else {
    std::size_t left_out = 0;
    const bool decided = decide_receivers(scene, elements, plan.interreflection, plan, left_out);
    std::string source_level;
    const std::size_t enclosed = leave_out_enclosed_backs(scene, elements, plan, source_level);
    const std::string inside = enclosed > 0 ? std::to_string(enclosed) + " back faces of two-sided texels lie inside closed solids "
                                              "(winding number above the light sources', " + source_level +
                                                  ") and are left out of the receivers"
                                            : "";
    const auto with_inside = [&](std::string reason) { return inside.empty() ? reason : reason + "; " + inside; };
    if (!decided) {
      plan.decisions.push_back({"receivers", enclosed == 0,
                                with_inside("the pair test would take over its budget of " +
                                            std::to_string(static_cast<long long>(kReceiverTestBudget)) +
                                            " tests, so it left no texel out")});
    } else if (enclosed > 0) {
      plan.decisions.push_back({"receivers", false, with_inside(left_out > 0 ? std::to_string(left_out) + " of " + std::to_string(n) +
                                                                                   " texels face no source of light"
                                                                             : "every other texel faces a source of light")});
    } else if (left_out == 0 && plan.unreaching_emitters.empty()) {
      plan.decisions.push_back({"receivers", true,
                                with_inside(std::string("every texel faces a source of light and every emitting texel faces a surface") +
                                            (plan.interreflection ? "" : " (direct light only)"))});
    } else {
      std::string reason;
      if (left_out > 0)
        reason = std::to_string(left_out) + " of " + std::to_string(n) + " texels face no " +
                 (plan.interreflection ? "emitter, light or reflecting surface" : "emitter or light (direct light only)") +
                 " and are left out of the receivers";
      if (!plan.unreaching_emitters.empty())
        reason += (reason.empty() ? "" : "; ") + std::to_string(plan.unreaching_emitters.size()) +
                  " emitting texels face no surface: their light leaves the scene and they are not shot";
      plan.decisions.push_back({"receivers", false, with_inside(reason)});
    }
  }

  return plan;
}

nlohmann::json EffectPlan::to_json() const {
  nlohmann::json out = nlohmann::json::array();
  for (const EffectDecision& d : decisions) out.push_back({{"effect", d.name}, {"simulated", d.simulated}, {"reason", d.reason}});
  return out;
}

}  // namespace radbake
