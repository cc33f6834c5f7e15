// The effect plan (server/engine/effect_plan.h, docs/effects.md): each rule where it applies and
// where it must not, and, on both backends, that a bake which skips the work gives the answer of
// the bake that does it (effects forced on).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "effect_plan.h"
#include "effect_scenes.h"
#include "gpu_support.h"

namespace radbake::test {
namespace {

const EffectDecision& decision(const EffectPlan& plan, const std::string& name) {
  for (const EffectDecision& d : plan.decisions)
    if (d.name == name) return d;
  throw std::runtime_error("no decision for " + name);
}

EffectPlan plan_for(const SceneBuilder& builder, const std::vector<std::string>& settings = {}) {
  const Scene scene = builder.load();
  std::vector<std::string> all = {"lightmap.resolution=64", "lightmap.texels_per_meter=8"};
  all.insert(all.end(), settings.begin(), settings.end());
  const Settings parsed = parse_settings(all);
  const Atlas atlas = build_atlas(scene, parsed);
  const Elements elements = build_elements(scene, atlas);
  return plan_effects(scene, elements, parsed);
}

TEST(EffectPlan, NothingToLightMeansNoSolve) {
  const SceneBuilder dark = dark_box();
  const EffectPlan plan = plan_for(dark);
  EXPECT_FALSE(plan.light);
  EXPECT_FALSE(decision(plan, "light").simulated);
  EXPECT_NE(decision(plan, "light").reason.find("no surface emits"), std::string::npos) << decision(plan, "light").reason;
  EXPECT_TRUE(plan_for(lit_box()).light);
  EXPECT_TRUE(plan_for(dark, {"effects.light=on"}).light);
  EXPECT_FALSE(plan_for(lit_box(), {"effects.light=off"}).light);
}

TEST(EffectPlan, VisibilityIsSkippedOnlyWhereNothingCanShadow) {
  const EffectPlan box = plan_for(lit_box());
  EXPECT_FALSE(box.visibility) << decision(box, "visibility").reason;
  EXPECT_TRUE(box.shots_closed);
  const EffectPlan ground = plan_for(ground_plane());
  EXPECT_FALSE(ground.visibility) << decision(ground, "visibility").reason;
  EXPECT_FALSE(ground.shots_closed);

  // Must not apply: a block in the box; the light outside the box; an open box (the maps decide
  // which shots are closed); the job asking for visibility.
  const EffectPlan block = plan_for(box_with_block());
  EXPECT_TRUE(block.visibility);
  EXPECT_NE(decision(block, "visibility").reason.find("both sides of its plane"), std::string::npos) << decision(block, "visibility").reason;
  const EffectPlan outside = plan_for(lit_box({0.5, 2, 0.5}));
  EXPECT_TRUE(outside.visibility);
  EXPECT_NE(decision(outside, "visibility").reason.find("light 0"), std::string::npos) << decision(outside, "visibility").reason;
  SceneBuilder open;
  const int grey = open.add_material({});
  open.add_quad({0, 0, 0}, {0, 0, 1}, {1, 0, 0}, grey);  // floor
  open.add_quad({0, 0, 1}, {0, 1, 0}, {1, 0, 0}, grey);  // back wall, facing -z
  open.add_light({.type = "point", .position = {0.5, 0.5, 0.5}});
  EXPECT_TRUE(plan_for(open).visibility) << decision(plan_for(open), "visibility").reason;
  EXPECT_FALSE(plan_for(open, {"solver.normalize_shots=off"}).visibility);
  EXPECT_TRUE(plan_for(lit_box(), {"effects.visibility=on"}).visibility);
  // A sun over a box: the box's far wall shadows its near one.
  SceneBuilder sunlit;
  sunlit.add_box_interior({0, 0, 0}, {1, 1, 1}, sunlit.add_material({}));
  sunlit.add_light({.type = "directional"});
  EXPECT_TRUE(plan_for(sunlit).visibility);
}

TEST(EffectPlan, InterreflectionNeedsSomethingThatReflects) {
  EXPECT_TRUE(plan_for(lit_box()).interreflection);
  const EffectPlan black = plan_for(lit_box({0.5, 0.5, 0.5}, 0.0));
  EXPECT_FALSE(black.interreflection);
  EXPECT_NE(decision(black, "interreflection").reason.find("every reflectance is zero"), std::string::npos);
  EXPECT_FALSE(plan_for(lit_box(), {"effects.interreflection=off"}).interreflection);
  EXPECT_TRUE(plan_for(lit_box({0.5, 0.5, 0.5}, 0.0), {"effects.interreflection=on"}).interreflection);
}

class EffectsAgree : public BackendTest {};

void property(const std::string& key, double value) {
  char text[32];
  std::snprintf(text, sizeof text, "%.3g", value);
  ::testing::Test::RecordProperty(key, text);
}

struct Agreement {
  double relative_rms = 0, worst = 0;
};

Agreement compare_irradiance(const BakeResult& a, const BakeResult& b) {
  EXPECT_EQ(a.solution.irradiance.size(), b.solution.irradiance.size());
  double sum_sq = 0, sum_ref = 0, peak = 0;
  for (double v : a.solution.irradiance) peak = std::max(peak, v);
  Agreement out;
  for (std::size_t i = 0; i < std::min(a.solution.irradiance.size(), b.solution.irradiance.size()); ++i) {
    const double d = b.solution.irradiance[i] - a.solution.irradiance[i];
    sum_sq += d * d, sum_ref += a.solution.irradiance[i] * a.solution.irradiance[i];
    out.worst = std::max(out.worst, std::abs(d) / std::max(a.solution.irradiance[i], 0.1 * peak));
  }
  out.relative_rms = sum_ref > 0 ? std::sqrt(sum_sq / sum_ref) : std::sqrt(sum_sq);
  return out;
}

const std::vector<std::string> kSmall = {"lightmap.resolution=64", "lightmap.texels_per_meter=8", "solver.stop_residual=1e-3"};

std::vector<std::string> with(std::vector<std::string> settings, const std::vector<std::string>& more) {
  settings.insert(settings.end(), more.begin(), more.end());
  return settings;
}

TEST_P(EffectsAgree, ADarkSceneIsZeroWithoutASolve) {
  const SceneBuilder dark = dark_box();
  const BakeResult skipped = bake_scene(dark, kSmall);
  const BakeResult solved = bake_scene(dark, with(kSmall, {"effects.light=on"}));
  EXPECT_FALSE(skipped.plan.light);
  EXPECT_EQ(skipped.solution.last.iteration, 0);
  EXPECT_NE(skipped.solution.device.find("nothing to light"), std::string::npos);
  EXPECT_EQ(skipped.solution.irradiance, solved.solution.irradiance);  // zero, exactly
  EXPECT_EQ(*std::max_element(skipped.solution.radiosity.begin(), skipped.solution.radiosity.end()), 0.0);
}

TEST_P(EffectsAgree, AConvexBoxNeedsNoVisibility) {
  const BakeResult skipped = bake_scene(lit_box(), kSmall);
  const BakeResult full = bake_scene(lit_box(), with(kSmall, {"effects.visibility=on"}));
  ASSERT_FALSE(skipped.plan.visibility);
  ASSERT_TRUE(full.plan.visibility);
  const Agreement a = compare_irradiance(full, skipped);
  property("relative_rms", a.relative_rms);
  property("worst", a.worst);
  property("visibility_ms_full", full.solution.gpu_passes.visibility_ms);
  property("visibility_ms_skipped", skipped.solution.gpu_passes.visibility_ms);
  // Measured: identical to the last digit on both backends (the maps found nothing hidden, and
  // every shot closed). Before the receivers stopped culling at the rim (receivers.comp.glsl
  // near_rim) the vulkan bake with maps was the one off, by 17%.
  EXPECT_LT(a.relative_rms, 1e-6);
  EXPECT_EQ(skipped.solution.conservation.closed, skipped.solution.conservation.shots);
  EXPECT_EQ(full.solution.conservation.closed, full.solution.conservation.shots);
}

TEST_P(EffectsAgree, AGroundPlaneNeedsNoVisibility) {
  const BakeResult skipped = bake_scene(ground_plane(), kSmall);
  const BakeResult full = bake_scene(ground_plane(), with(kSmall, {"effects.visibility=on"}));
  ASSERT_FALSE(skipped.plan.visibility);
  const Agreement a = compare_irradiance(full, skipped);
  property("relative_rms", a.relative_rms);
  property("worst", a.worst);
  EXPECT_LT(a.relative_rms, 1e-6);  // measured: identical
}

TEST_P(EffectsAgree, BlackSurfacesShootOnce) {
  const SceneBuilder b = black_box_with_lamp();
  const BakeResult skipped = bake_scene(b, kSmall);
  const BakeResult full = bake_scene(b, with(kSmall, {"effects.interreflection=on"}));
  ASSERT_FALSE(skipped.plan.interreflection);
  ASSERT_TRUE(skipped.plan.visibility);
  EXPECT_EQ(skipped.solution.irradiance, full.solution.irradiance);  // rho U = 0 either way: exactly the same
  EXPECT_EQ(skipped.solution.last.shots, full.solution.last.shots);
}

TEST_P(EffectsAgree, DirectOnlyIsTheFirstBounce) {
  // effects.interreflection=off on a grey box with a block: H is what the same box in black
  // receives, B = rho H (nothing emits but the light), nothing is left unshot, and the balance
  // holds with the reflected light counted as unfollowed.
  const BakeResult direct = bake_scene(box_with_block(), with(kSmall, {"effects.interreflection=off"}));
  const BakeResult black = bake_scene(box_with_block(0.0), kSmall);
  ASSERT_FALSE(direct.plan.interreflection);
  ASSERT_FALSE(black.plan.interreflection);
  const EnergyBalance& e = direct.solution.energy;
  EXPECT_GT(e.unfollowed, 0.1 * e.emitted);
  EXPECT_NEAR(e.emitted, e.absorbed + e.unshot + e.escaped + e.unfollowed, 1e-5 * e.emitted);
  EXPECT_LT(e.unshot, 1e-9 * e.emitted);
  const Agreement a = compare_irradiance(black, direct);
  property("relative_rms", a.relative_rms);
  EXPECT_LT(a.relative_rms, 1e-6);
  for (std::size_t i = 0; i < direct.elements.size(); ++i)
    for (int c = 0; c < 3; ++c) {
      const double b = direct.solution.radiosity[3 * i + c], h = direct.solution.irradiance[3 * i + c];
      ASSERT_NEAR(b, direct.elements.reflectance(i)[c] * h, 1e-5 * std::max(h, 1e-3)) << "texel " << i;
    }
}

std::string backend_name(const ::testing::TestParamInfo<std::string>& param) { return param.param; }
INSTANTIATE_TEST_SUITE_P(Backends, EffectsAgree, ::testing::ValuesIn(kBackends), backend_name);

}  // namespace
}  // namespace radbake::test
