#include "effect_plan.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <string>
#include <tuple>

#include <nlohmann/json.hpp>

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
    for (std::size_t l = 0; l < scene.lights.size(); ++l) {
      const Light& light = scene.lights[l];
      if (side == 0) continue;  // a flat scene: every light sees it from one side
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

}  // namespace

EffectPlan simulate_everything() {
  EffectPlan plan;
  for (const char* name : {"light", "visibility", "interreflection"}) plan.decisions.push_back({name, true, "no effect plan"});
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

  return plan;
}

nlohmann::json EffectPlan::to_json() const {
  nlohmann::json out = nlohmann::json::array();
  for (const EffectDecision& d : decisions) out.push_back({{"effect", d.name}, {"simulated", d.simulated}, {"reason", d.reason}});
  return out;
}

}  // namespace radbake
