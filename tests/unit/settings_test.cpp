#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "error_model.h"
#include "settings.h"

namespace radbake {
namespace {

std::string error_key(const std::string& kv) {
  try {
    parse_settings({kv});
  } catch (const SettingsError& e) {
    return e.key();
  }
  return "(accepted)";
}

TEST(Settings, DefaultsAndOverrides) {
  const Settings s = parse_settings({"lightmap.resolution=512", "solver.subdisks=3", "solver.stop_residual=1e-4"});
  EXPECT_EQ(s.lightmap_resolution, 512);
  EXPECT_EQ(s.solver_subdisks, 3);
  EXPECT_DOUBLE_EQ(s.solver_stop_residual, 1e-4);
  EXPECT_EQ(s.solver_backend, Backend::vulkan);
  EXPECT_EQ(settings_to_json(s)["lightmap.resolution"], 512);
}

TEST(Settings, ErrorsNameTheKey) {
  EXPECT_EQ(error_key("lightmap.resoluton=5"), "lightmap.resoluton");
  EXPECT_EQ(error_key("lightmap.resolution=big"), "lightmap.resolution");
  EXPECT_EQ(error_key("lightmap.resolution=2"), "lightmap.resolution");
  EXPECT_EQ(error_key("solver.subdisks=2.5"), "solver.subdisks");
  EXPECT_EQ(error_key("solver.stop_residual=nan"), "solver.stop_residual");
  EXPECT_EQ(error_key("solver.backend=quantum"), "solver.backend");
  EXPECT_EQ(error_key("novalue"), "novalue");
}

// The presets are target errors (docs/accuracy.md "Presets"); a job that names no accuracy key
// gets preview, one that names any is custom: its keys mean what they say, the rest keep the
// plain defaults.
TEST(Settings, PresetsComeFirstAndExplicitKeysRefineThem) {
  const Settings draft = parse_settings({"solver.patch_size=2", "quality=draft"});
  EXPECT_EQ(draft.quality, "draft");
  EXPECT_EQ(draft.quality_target_error, 0.05);
  EXPECT_EQ(draft.solver_patch_size, 2) << "the explicit key wins wherever it is";
  EXPECT_GT(draft.solver_stop_chart_residual, 0);
  const Settings production = parse_settings({"quality=production"});
  EXPECT_EQ(production.quality_target_error, 0.01);
  EXPECT_EQ(production.gpu_visibility_resolution, 1024) << "512-pixel maps' term alone is 1%";
  EXPECT_TRUE(production.target_error_warning.empty()) << production.target_error_warning;
  EXPECT_EQ(parse_settings({"quality=preview"}).quality_target_error, 0.02);

  for (const std::vector<std::string>& keyless : {std::vector<std::string>{}, {"lightmap.resolution=256", "solver.max_seconds=60"}}) {
    const Settings job = parse_settings(keyless);
    EXPECT_EQ(job.quality, "preview");
    EXPECT_EQ(job.quality_target_error, 0.02);
    EXPECT_EQ(job.solver_patch_size, parse_settings({"quality.target_error=0.02"}).solver_patch_size);
  }
  for (const char* accuracy_key : {"solver.patch_size=1", "solver.stop_residual=1e-3", "gpu.visibility_resolution=256", "quality=custom"}) {
    const Settings custom = parse_settings({accuracy_key});
    EXPECT_EQ(custom.quality, "custom") << accuracy_key;
    EXPECT_EQ(custom.quality_target_error, 0) << accuracy_key;
    EXPECT_EQ(custom.solver_stop_chart_residual, 0) << accuracy_key;
    EXPECT_FALSE(custom.solver_extrapolate) << accuracy_key;
  }
  EXPECT_EQ(parse_settings({"quality=custom"}).solver_patch_size, Settings{}.solver_patch_size);

  // Where the atlas cannot reach a preset's target, the target is raised to 1.25 times the
  // finest floor and the warning says what would reach the preset's; a target the job gives
  // itself stays.
  const Settings coarse = parse_settings({"lightmap.resolution=32"});
  const double finest = estimate_error(floor_inputs(coarse, 32), 0, 0).floor;
  EXPECT_GT(finest, 0.02);
  EXPECT_EQ(coarse.solver_patch_size, 1);
  EXPECT_NEAR(coarse.quality_target_error, finest / 0.8, 1e-12);
  EXPECT_NE(coarse.target_error_warning.find("quality=preview aims at 0.02"), std::string::npos) << coarse.target_error_warning;
  EXPECT_NE(coarse.target_error_warning.find("lightmap.resolution"), std::string::npos) << coarse.target_error_warning;
  const Settings asked = parse_settings({"lightmap.resolution=32", "quality.target_error=0.02"});
  EXPECT_EQ(asked.quality_target_error, 0.02);
  EXPECT_NE(asked.target_error_warning.find("raise lightmap.resolution"), std::string::npos) << asked.target_error_warning;

  EXPECT_EQ(error_key("quality=perfect"), "quality");
  EXPECT_EQ(error_key("solver.ambient=maybe"), "solver.ambient");
  EXPECT_TRUE(parse_settings({"solver.ambient=on"}).solver_ambient);
}

// quality.target_error (error_model.h): at 256 texels a 5% target takes 256-pixel maps shrinking
// to 128, 8 x 8 patches with the lamp's texels in 4 x 4 ones, the tail, and stops on the chart
// residual where the model's residual term takes what the floor leaves.
TEST(Settings, TargetErrorPicksPatchesTheTailAndTheChartResidual) {
  const Settings s = parse_settings({"quality.target_error=0.05"});
  EXPECT_EQ(s.solver_patch_size, 8);
  EXPECT_EQ(s.solver_emitter_patch_size, 4);
  EXPECT_TRUE(s.solver_extrapolate);
  EXPECT_EQ(s.gpu_visibility_resolution, 256);
  EXPECT_EQ(s.gpu_visibility_min_resolution, 128) << "dim shots on half-side maps";
  const double maps = ErrorModel::kFloorPerSqrtMapPixel / std::sqrt(std::sqrt(256.0 * 128.0));
  const double floor = std::sqrt(maps * maps + std::pow(ErrorModel::kFloorPerEmitterTexel * 4 / 256, 2) +
                                 std::pow(ErrorModel::kFloorPerPatchTexel * 8 / 256, 2));
  const double left = std::sqrt(0.05 * 0.05 - floor * floor);
  EXPECT_NEAR(s.solver_stop_chart_residual, left / ErrorModel::kChartResidualGainWithTail, 1e-12);
  const ErrorEstimate at_stop = estimate_error(floor_inputs(s, 256), s.solver_stop_chart_residual, ErrorModel::kChartResidualGainWithTail);
  EXPECT_NEAR(at_stop.estimate, 0.05, 1e-12) << "the stop is where the estimate meets the target";
  // The tail's error term has a stop of its own at the same part of the target, and the estimate
  // takes the larger of the two residual terms.
  EXPECT_NEAR(s.solver_stop_tail_error, left, 1e-12);
  const ErrorEstimate at_both =
      estimate_error(floor_inputs(s, 256), s.solver_stop_chart_residual, ErrorModel::kChartResidualGainWithTail, s.solver_stop_tail_error);
  EXPECT_NEAR(at_both.estimate, 0.05, 1e-12);
  const ErrorEstimate tail_larger = estimate_error(floor_inputs(s, 256), 0.1, ErrorModel::kChartResidualGainWithTail, 0.07);
  EXPECT_NEAR(tail_larger.tail_term, 0.07, 1e-15);
  EXPECT_NEAR(tail_larger.residual_term, 0.07, 1e-15) << "the tail's 0.07 is above k r = 0.008";
  EXPECT_NEAR(tail_larger.estimate, std::hypot(floor, 0.07), 1e-12);
  EXPECT_NEAR(estimate_error(floor_inputs(s, 256), 0.5, ErrorModel::kChartResidualGainWithTail, 0.01).residual_term,
              0.5 * ErrorModel::kChartResidualGainWithTail, 1e-15);
  // f t where the next bounce carries half the tail or more, in proportion to it below.
  EXPECT_NEAR(ErrorModel::tail_term(0.2, 0.5), ErrorModel::kTailShareGain * 0.2, 1e-15);
  EXPECT_NEAR(ErrorModel::tail_term(0.2, 5.0), ErrorModel::kTailShareGain * 0.2, 1e-15) << "open scenes: never above f t";
  EXPECT_NEAR(ErrorModel::tail_term(0.2, 0.1), ErrorModel::kTailShareGain * 0.2 * 0.2, 1e-15) << "rho 0.9: a fifth of it";
  EXPECT_EQ(ErrorModel::tail_term(0.2, 0.0), 0.0);
  EXPECT_EQ(parse_settings({"quality=custom"}).gpu_visibility_min_resolution, 0) << "outside target mode every map is full";
  EXPECT_EQ(parse_settings({"quality=custom"}).solver_emitter_patch_size, 0) << "outside target mode emitters share the patches";
  EXPECT_EQ(parse_settings({"quality.target_error=0.05", "gpu.visibility_min_resolution=256"}).gpu_visibility_min_resolution, 256);
  EXPECT_TRUE(s.target_error_warning.empty());

  // Tighter targets keep the 8 x 8 patches as long as finer lamp patches make room: at 2% the
  // lamp shoots 2 x 2 patches; below 2% the maps are production's (512, to 256).
  const Settings two = parse_settings({"quality.target_error=0.02"});
  EXPECT_EQ(two.solver_patch_size, 8);
  EXPECT_EQ(two.solver_emitter_patch_size, 2);
  EXPECT_EQ(parse_settings({"quality.target_error=0.015"}).gpu_visibility_resolution, 512);
  EXPECT_EQ(parse_settings({"quality.target_error=0.01"}).gpu_visibility_resolution, 1024);
  // A loose target leaves the lamp in the patches (0) and stops no later than where the model
  // was measured to hold.
  const Settings loose = parse_settings({"quality.target_error=0.1"});
  EXPECT_EQ(loose.solver_emitter_patch_size, 0);
  EXPECT_EQ(loose.solver_stop_chart_residual, ErrorModel::kLargestChartResidualStop);

  // Keys the job gives are kept: its patch sizes, its stop residual keeps the residual stop
  // (with the tail's gain), its tail switch too; the ambient term rules the tail out.
  const Settings patches = parse_settings({"quality.target_error=0.05", "solver.patch_size=4", "solver.emitter_patch_size=1"});
  EXPECT_EQ(patches.solver_patch_size, 4);
  EXPECT_EQ(patches.solver_emitter_patch_size, 1);
  const Settings residual = parse_settings({"quality.target_error=0.05", "solver.stop_residual=0.01"});
  EXPECT_EQ(residual.solver_stop_chart_residual, 0);
  EXPECT_EQ(residual.solver_stop_residual, 0.01);
  EXPECT_EQ(residual.solver_stop_tail_error, 0) << "the tail's stop is a condition of the chart residual's";
  EXPECT_EQ(parse_settings({"quality.target_error=0.05", "solver.stop_tail_error=0.5"}).solver_stop_tail_error, 0.5);
  EXPECT_EQ(error_key("solver.stop_tail_error=0.1"), "solver.stop_tail_error") << "without the chart-residual stop";
  const Settings no_tail = parse_settings({"quality.target_error=0.05", "solver.extrapolate=off"});
  EXPECT_FALSE(no_tail.solver_extrapolate);
  EXPECT_EQ(no_tail.solver_stop_tail_error, 0);
  EXPECT_GT(no_tail.solver_stop_chart_residual, 0);
  EXPECT_LT(no_tail.solver_stop_chart_residual, s.solver_stop_chart_residual) << "without the tail the chart residual's gain is larger";
  const Settings ambient = parse_settings({"quality.target_error=0.05", "solver.ambient=on"});
  EXPECT_FALSE(ambient.solver_extrapolate);
  EXPECT_EQ(error_key("solver.extrapolate=on") + error_key("solver.ambient=on"), "(accepted)(accepted)");
  EXPECT_THROW(parse_settings({"solver.ambient=on", "solver.extrapolate=on"}), SettingsError);

  // A target below the floor warns and names what would reach it: the atlas resolution while
  // the patches' terms stand in the way, the maps once theirs does.
  const Settings tight = parse_settings({"quality.target_error=0.005"});
  EXPECT_EQ(tight.solver_patch_size, 1);
  EXPECT_NE(tight.target_error_warning.find("gpu.visibility_resolution"), std::string::npos) << tight.target_error_warning;
  const Settings coarse_atlas = parse_settings({"quality.target_error=0.03", "lightmap.resolution=16"});
  EXPECT_NE(coarse_atlas.target_error_warning.find("raise lightmap.resolution to at least"), std::string::npos) << coarse_atlas.target_error_warning;
}

TEST(Settings, EveryKeyIsDocumented) {
  std::ifstream in(RADBAKE_SOURCE_DIR "/docs/settings.md");
  ASSERT_TRUE(in) << "docs/settings.md is missing";
  std::stringstream text;
  text << in.rdbuf();
  for (const std::string& key : setting_keys()) EXPECT_NE(text.str().find("`" + key + "`"), std::string::npos) << key;
}

}  // namespace
}  // namespace radbake
