#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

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
  EXPECT_EQ(s.solver_backend, "vulkan");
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

TEST(Settings, PresetsComeFirstAndExplicitKeysRefineThem) {
  const Settings draft = parse_settings({"solver.patch_size=2", "quality=draft"});
  EXPECT_EQ(draft.quality, "draft");
  EXPECT_EQ(draft.solver_patch_size, 2) << "the explicit key wins wherever it is";
  EXPECT_EQ(draft.gpu_visibility_resolution, 128);
  const Settings production = parse_settings({"quality=production"});
  EXPECT_EQ(production.solver_patch_size, 1);
  EXPECT_EQ(production.gpu_visibility_resolution, 512);
  EXPECT_EQ(parse_settings({}).quality, "custom");
  EXPECT_EQ(error_key("quality=perfect"), "quality");
  EXPECT_EQ(error_key("solver.ambient=maybe"), "solver.ambient");
  EXPECT_TRUE(parse_settings({"solver.ambient=on"}).solver_ambient);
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
