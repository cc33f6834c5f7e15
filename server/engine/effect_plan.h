// Which effects a bake simulates (issue 6, docs/effects.md). plan_effects() reads the scene, its
// elements and the job's effects.* settings and decides, per effect, whether the solvers do the
// work; the solvers obey the plan, and report.json lists every decision with its reason.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "elements.h"
#include "scene.h"
#include "settings.h"

namespace radbake {

struct EffectDecision {
  std::string name;    // "light", "visibility", "interreflection", "colour", "receivers"
  bool simulated = true;
  std::string reason;  // why, in words, naming what decided it
};

struct EffectPlan {
  // false: nothing emits (or effects.light=off); the answer is zero and no solver runs.
  bool light = true;
  // false: no surface can come between two others, so every receiver that faces a shooter sees
  // it: the visibility pass is not run.
  bool visibility = true;
  // With visibility off, whether every shot's hemisphere is closed by the scene (a watertight
  // convex enclosure), which the visibility maps would otherwise tell (docs/gpu.md
  // "Conservation").
  bool shots_closed = false;
  // false: light is not reflected onward (all reflectances zero, or effects.interreflection=off):
  // emitters and lights shoot once and B = E + rho H is the first bounce.
  bool interreflection = true;
  // false: every reflectance, emission and light is grey (r = g = b exactly), so the three
  // channels are the same sum: one is computed and copied to the others.
  bool colour = true;
  // The receivers rule. Per element, 0 if no source can send it light (facing away from every
  // emitter and light in a direct-only bake, or from every surface): it is left out of the
  // receivers and apply passes. Empty: every element receives.
  std::vector<std::uint8_t> receives;
  // Emitting elements in front of which no element lies: their light leaves the scene, so they
  // are not shot; their power counts as escaped from the start.
  std::vector<std::uint32_t> unreaching_emitters;
  // Per scene triangle, 1 where it is two-sided and its back lies inside a closed solid (the
  // backs-inside-solids rule, docs/effects.md): those backs are left out of the receivers, so
  // seen from behind the triangle absorbs, as a single-sided one does. Empty: none.
  std::vector<std::uint8_t> enclosed_backs;
  std::vector<EffectDecision> decisions;

  bool receiver(std::size_t element) const { return receives.empty() || receives[element] != 0; }
  // Whether triangle t receives light on its back: two-sided, its back not inside a solid.
  bool back_receives(const Triangle& triangle, std::size_t t) const {
    return triangle.double_sided && (enclosed_backs.empty() || enclosed_backs[t] == 0);
  }

  nlohmann::json to_json() const;
};

// Everything simulated: what a solver does without a plan.
EffectPlan simulate_everything();

// Above this many plane x vertex tests the convexity test is not run and visibility is kept.
constexpr double kConvexityTestBudget = 5e7;
// Above this many source x receiver tests the receivers rule stops and keeps every element.
constexpr double kReceiverTestBudget = 2e8;

EffectPlan plan_effects(const Scene& scene, const Elements& elements, const Settings& settings);

}  // namespace radbake
