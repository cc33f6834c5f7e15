// The effect plan (server/engine/effect_plan.h, docs/effects.md): each rule where it applies and
// where it must not, and, on both backends, that a bake which skips the work gives the answer of
// the bake that does it (effects forced on).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "bake_helpers.h"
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

// Blender writes lamps in candela and lux (its watts x 683) but emission as it is: the bake says
// so when lights and emitters are a hundredfold apart, and lights.units=photometric reads the
// lights divided by 683.
TEST(LightUnits, PhotometricLightsAreReadPer683AndAMismatchIsNamed) {
  SceneBuilder b;
  b.add_quad({-1, 0, -1}, {0, 0, 2}, {2, 0, 0}, b.add_material({}));  // a 2 m floor facing up
  b.add_quad({-1, 2, -1}, {2, 0, 0}, {0, 0, 2}, b.add_material({.name = "lamp", .emissive = {0.5, 0.5, 0.5}}));  // 18.8 W down
  b.add_light({.type = "point", .intensity = 100, .position = {0, 1, 0}});  // 3770 W, or 5.5 W read as candela
  const auto run = [&](const std::string& units) {
    return bake_scene(b, {"lights.units=" + units, "solver.backend=reference", "lightmap.resolution=16", "solver.max_iterations=1"});
  };
  const auto warned = [](const BakeResult& r) {
    for (const std::string& w : r.scene.report.warnings)
      if (w.find("emissive surfaces about") != std::string::npos) return w;
    return std::string();
  };
  const BakeResult radiometric = run("radiometric");
  EXPECT_DOUBLE_EQ(radiometric.scene.lights.at(0).intensity.x, 100);
  const std::string warning = warned(radiometric);
  EXPECT_NE(warning.find("the lights send about 3.77e+03 W and the emissive surfaces about 18.8 W, 200 times more"), std::string::npos)
      << warning;
  EXPECT_NE(warning.find("lights.units=photometric reads the lights divided by 683"), std::string::npos) << warning;

  const BakeResult photometric = run("photometric");
  EXPECT_DOUBLE_EQ(photometric.scene.lights.at(0).intensity.x, 100.0 / 683);
  EXPECT_EQ(warned(photometric), "");
  EXPECT_EQ(photometric.settings.lights_units, "photometric");
  EXPECT_THROW(parse_settings({"lights.units=lux"}), SettingsError);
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

TEST(EffectPlan, ColourIsOneChannelOnlyWhereEverythingIsGrey) {
  const EffectPlan grey = plan_for(lit_box());
  EXPECT_FALSE(grey.colour);
  EXPECT_NE(decision(grey, "colour").reason.find("every reflectance, emission and light is grey"), std::string::npos);
  // Must not apply: one coloured wall; a coloured light; the job asking for colour.
  const EffectPlan red = plan_for(box_with_red_wall());
  EXPECT_TRUE(red.colour);
  EXPECT_NE(decision(red, "colour").reason.find("reflectance of texel"), std::string::npos) << decision(red, "colour").reason;
  SceneBuilder warm = lit_box();
  warm.add_light({.type = "point", .color = {1, 0.8, 0.6}, .intensity = 1, .position = {0.2, 0.2, 0.2}});
  EXPECT_TRUE(plan_for(warm).colour) << decision(plan_for(warm), "colour").reason;
  EXPECT_NE(decision(plan_for(warm), "colour").reason.find("light 1"), std::string::npos);
  EXPECT_TRUE(plan_for(lit_box(), {"effects.colour=on"}).colour);
  EXPECT_THROW(parse_settings({"effects.colour=off"}), SettingsError);
}

TEST(EffectPlan, ReceiversAreLeftOutOnlyWhereNothingCanReachThem) {
  const SceneBuilder room = lamp_room();
  const Scene scene = room.load();
  const Settings direct = parse_settings({"lightmap.resolution=64", "lightmap.texels_per_meter=8", "effects.interreflection=off"});
  const Elements elements = build_elements(scene, build_atlas(scene, direct));
  const EffectPlan plan = plan_effects(scene, elements, direct);
  ASSERT_EQ(plan.receives.size(), elements.size()) << decision(plan, "receivers").reason;
  EXPECT_FALSE(decision(plan, "receivers").simulated);
  std::size_t ceiling = 0, underside = 0, left_out = 0;
  for (std::size_t j = 0; j < elements.size(); ++j) {
    const Vec3 p = elements.position(j), n = elements.normal(j);
    left_out += !plan.receiver(j);
    if (n.y < -0.9 && p.y > 0.999) {
      ++ceiling;
      EXPECT_FALSE(plan.receiver(j)) << "ceiling texel " << j;
    }
    if (n.y < -0.9 && std::abs(p.y - 0.45) < 1e-6) {
      ++underside;
      EXPECT_FALSE(plan.receiver(j)) << "shelf underside texel " << j;
    }
    if (n.y > 0.9) {
      EXPECT_TRUE(plan.receiver(j)) << "texel " << j << " faces up, at the lamp";
    }
    // Whatever is left out faces down or lies above the lamp.
    if (!plan.receiver(j)) {
      EXPECT_TRUE(n.y < -0.9 || p.y > 0.99) << "texel " << j;
    }
  }
  EXPECT_GT(ceiling, 0u);
  EXPECT_GT(underside, 0u);
  EXPECT_GE(left_out, ceiling + underside);
  EXPECT_NE(decision(plan, "receivers").reason.find(std::to_string(left_out) + " of"), std::string::npos) << decision(plan, "receivers").reason;
  EXPECT_TRUE(plan.unreaching_emitters.empty());

  // Must not apply: with bounces the floor lights the ceiling and the shelf's underside; the job
  // asking for every receiver.
  const EffectPlan bounced = plan_for(room);
  EXPECT_TRUE(bounced.receives.empty());
  EXPECT_TRUE(decision(bounced, "receivers").simulated) << decision(bounced, "receivers").reason;
  EXPECT_TRUE(plan_for(room, {"effects.interreflection=off", "effects.receivers=on"}).receives.empty());
  EXPECT_THROW(parse_settings({"effects.receivers=off"}), SettingsError);
}

TEST(EffectPlan, AnEmitterFacingNothingIsNotShot) {
  const SceneBuilder sky = ground_with_sky_lamp();
  const Scene scene = sky.load();
  const Settings settings = parse_settings({"lightmap.resolution=64", "lightmap.texels_per_meter=8"});
  const Elements elements = build_elements(scene, build_atlas(scene, settings));
  const EffectPlan plan = plan_effects(scene, elements, settings);
  std::size_t up = 0, down = 0;
  for (std::size_t i = 0; i < elements.size(); ++i)
    if (channel_sum(elements.emission(i)) > 0) (elements.normal(i).y > 0.9 ? up : down) += 1;
  ASSERT_GT(up, 0u);
  ASSERT_GT(down, 0u);
  ASSERT_EQ(plan.unreaching_emitters.size(), up) << decision(plan, "receivers").reason;
  for (std::uint32_t i : plan.unreaching_emitters) EXPECT_GT(elements.normal(i).y, 0.9) << "emitting texel " << i;
  EXPECT_NE(decision(plan, "receivers").reason.find(std::to_string(up) + " emitting texels face no surface"), std::string::npos);
  // Must not apply: the lamp over a box's floor.
  EXPECT_TRUE(plan_for(lamp_room()).unreaching_emitters.empty());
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
  ASSERT_EQ(skipped.scene.report.warnings.size(), 1u) << "a black answer is said, not left to be found";
  EXPECT_NE(skipped.scene.report.warnings[0].find("the scene has no light"), std::string::npos);
  EXPECT_TRUE(solved.scene.report.warnings.empty()) << "effects.light=on: the job asked for it";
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

TEST_P(EffectsAgree, GreyIsOneChannel) {
  const BakeResult grey = bake_scene(lit_box(), kSmall);
  const BakeResult full = bake_scene(lit_box(), with(kSmall, {"effects.colour=on"}));
  ASSERT_FALSE(grey.plan.colour);
  ASSERT_TRUE(full.plan.colour);
  const Agreement a = compare_irradiance(full, grey);
  property("relative_rms", a.relative_rms);
  EXPECT_LT(a.relative_rms, 1e-6);
  EXPECT_EQ(grey.solution.last.shots, full.solution.last.shots);
  for (std::size_t i = 0; i < grey.elements.size(); ++i)
    ASSERT_EQ(grey.solution.irradiance[3 * i], grey.solution.irradiance[3 * i + 2]) << "texel " << i;
}

TEST_P(EffectsAgree, ReceiversThatNothingReachesAreLeftOut) {
  const std::vector<std::string> direct = with(kSmall, {"effects.interreflection=off"});
  const BakeResult planned = bake_scene(lamp_room(), direct);
  const BakeResult full = bake_scene(lamp_room(), with(direct, {"effects.receivers=on"}));
  ASSERT_FALSE(planned.plan.receives.empty());
  ASSERT_TRUE(full.plan.receives.empty());
  const Agreement a = compare_irradiance(full, planned);
  property("relative_rms", a.relative_rms);
  EXPECT_LT(a.relative_rms, 1e-6);  // the factors left out are zero: the same sums
  for (std::size_t j = 0; j < planned.elements.size(); ++j) {
    if (!planned.plan.receiver(j)) {
      ASSERT_EQ(full.solution.irradiance[3 * j], 0.0) << "texel " << j << " was left out but receives";
    }
  }
}

TEST_P(EffectsAgree, AnEmitterFacingNothingIsNotShot) {
  const std::vector<std::string> settings = with(kSmall, {"solver.stop_residual=1e-5"});
  const BakeResult planned = bake_scene(ground_with_sky_lamp(), settings);
  const BakeResult full = bake_scene(ground_with_sky_lamp(), with(settings, {"effects.receivers=on"}));
  ASSERT_FALSE(planned.plan.unreaching_emitters.empty());
  const Agreement a = compare_irradiance(full, planned);
  property("relative_rms", a.relative_rms);
  EXPECT_LT(a.relative_rms, 1e-5);
  EXPECT_LT(planned.solution.last.shots, full.solution.last.shots);
  // Its light leaves the scene either way: counted as escaped from the start.
  const EnergyBalance &e = planned.solution.energy, &f = full.solution.energy;
  EXPECT_NEAR(e.emitted, e.absorbed + e.unshot + e.escaped + e.unfollowed, 1e-5 * e.emitted);
  EXPECT_NEAR(e.escaped, f.escaped, 1e-4 * e.emitted);
}

std::string backend_name(const ::testing::TestParamInfo<std::string>& param) { return param.param; }
INSTANTIATE_TEST_SUITE_P(Backends, EffectsAgree, ::testing::ValuesIn(kBackends), backend_name);

}  // namespace
}  // namespace radbake::test
