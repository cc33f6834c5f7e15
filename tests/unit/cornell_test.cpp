// The real Cornell box (original Cornell data, converted by scenes/make_cornell_box.py).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "bake_helpers.h"
#include "image_io.h"

namespace radbake::test {
namespace {

const BakeResult& cornell_bake() {
  static const BakeResult result =
      bake(load_scene_file(cornell_box_path()), parse_settings({"lightmap.resolution=64", "solver.stop_residual=5e-3"}));
  return result;
}

TEST(CornellBox, ConvergesWithoutNaNAndBalancesEnergy) {
  const BakeResult& r = cornell_bake();
  EXPECT_EQ(r.solution.stop_reason, StopReason::converged);
  EXPECT_LE(r.solution.last.residual, 5e-3);
  for (double v : r.solution.radiosity) ASSERT_TRUE(std::isfinite(v) && v >= 0);
  for (double v : r.solution.irradiance) ASSERT_TRUE(std::isfinite(v) && v >= 0);
  const EnergyBalance& e = r.solution.energy;
  EXPECT_NEAR(e.emitted, e.absorbed + e.unshot + e.escaped, 1e-6 * e.emitted);  // float on the GPU
  // Emitted: pi x radiance (17 + 12 + 4) over the 0.01365 m^2 light.
  EXPECT_NEAR(e.emitted, kPi * 33 * 0.01365, 1e-3 * e.emitted);
  // The box is open at the front: some light leaves, most is absorbed.
  EXPECT_GT(e.escaped, 0.05 * e.emitted);
  EXPECT_GT(e.absorbed, 0.5 * e.emitted);
}

TEST(CornellBox, RedWallBleedsRedOntoTheFloorBesideIt) {
  const BakeResult& r = cornell_bake();
  // Floor texels (normal +y, height 0) near the red wall (x ~ 0.55) and near the green wall (x ~ 0).
  double red_side_r = 0, red_side_g = 0, green_side_r = 0, green_side_g = 0;
  for (std::size_t i = 0; i < r.elements.size(); ++i) {
    if (r.elements.normal_y[i] < 0.99 || r.elements.position_y[i] > 1e-3) continue;
    const double x = r.elements.position_x[i], z = r.elements.position_z[i];
    if (z < 0.05 || z > 0.5) continue;
    const double h_r = r.solution.irradiance[3 * i], h_g = r.solution.irradiance[3 * i + 1];
    if (x > 0.50) red_side_r += h_r, red_side_g += h_g;
    if (x < 0.05) green_side_r += h_r, green_side_g += h_g;
  }
  ASSERT_GT(red_side_g, 0);
  ASSERT_GT(green_side_g, 0);
  const double red_ratio = red_side_r / red_side_g, green_ratio = green_side_r / green_side_g;
  RecordProperty("floor_r_over_g_near_red_wall", std::to_string(red_ratio));
  RecordProperty("floor_r_over_g_near_green_wall", std::to_string(green_ratio));
  // The light's own R/G is 17/12 = 1.42; the red wall pushes it up, the green wall down.
  EXPECT_GT(red_ratio, 1.15 * (17.0 / 12.0));
  EXPECT_LT(green_ratio, 17.0 / 12.0);
}

TEST(CornellBox, BakeCommandWritesItsOutputs) {
  namespace fs = std::filesystem;
  const fs::path out = fs::temp_directory_path() / ("radbake-cli-" + std::to_string(::getpid()));
  fs::remove_all(out);
  const std::string command = std::string(RADBAKE_SERVER_BINARY) + " bake " + cornell_box_path() + " --out " + out.string() +
                              " --set lightmap.resolution=32 --set solver.stop_residual=0.05 --quiet";
  ASSERT_EQ(std::system(command.c_str()), 0) << command;
  for (const char* name : {"irradiance.exr", "radiosity.exr", "preview.png", "report.json", "scene.glb"})
    EXPECT_TRUE(fs::exists(out / name)) << name;

  std::ifstream report_file(out / "report.json");
  const nlohmann::json report = nlohmann::json::parse(report_file);
  EXPECT_GT(report["texels"].get<int>(), 100);
  EXPECT_EQ(report["triangles"], 32);
  EXPECT_EQ(report["solver"]["backend"], "vulkan");  // the default
  EXPECT_FALSE(report["solver"]["device"].get<std::string>().empty());
  EXPECT_GT(report["gpu_pass_ms"]["batches"].get<int>(), 0);
  EXPECT_EQ(report["gpu_pass_ms"]["batch_shooters"], 32) << "gpu.batch's default, which the small atlas does not cut";
  EXPECT_EQ(report["settings"]["lightmap.resolution"], 32);
  EXPECT_LE(report["residual"].get<double>(), 0.05);
  EXPECT_FALSE(report["history"].empty());
  EXPECT_EQ(report["history"].back()["iteration"], report["iterations"]);

  // The EXR has float RGBA; alpha marks covered texels; covered texel count matches the report.
  const image::RgbaImage exr = image::read_exr(out / "irradiance.exr");
  EXPECT_EQ(exr.width, 32);
  EXPECT_EQ(exr.height, 32);
  EXPECT_TRUE(exr.has_alpha);
  const std::vector<float>& pixels = exr.pixels;
  int covered = 0;
  for (std::size_t p = 0; p < pixels.size() / 4; ++p) {
    if (pixels[p * 4 + 3] > 0) ++covered;
  }
  EXPECT_EQ(covered, report["texels"].get<int>());

  // The written scene.glb loads and carries the lightmap UVs.
  const Scene baked = load_scene_file(out / "scene.glb");
  EXPECT_TRUE(baked.every_triangle_has_uv1);
  EXPECT_EQ(baked.triangles.size(), 32u);

  // Bad input: a clear message naming the problem, non-zero exit.
  const std::string bad = std::string(RADBAKE_SERVER_BINARY) + " bake " + cornell_box_path() + " --out " + out.string() +
                          " --set solver.subdisk=2 --quiet 2> " + (out / "err.txt").string();
  EXPECT_NE(std::system(bad.c_str()), 0);
  std::ifstream err(out / "err.txt");
  const std::string message((std::istreambuf_iterator<char>(err)), std::istreambuf_iterator<char>());
  EXPECT_NE(message.find("solver.subdisk"), std::string::npos) << message;
  fs::remove_all(out);
}

}  // namespace
}  // namespace radbake::test

namespace radbake::test {
namespace {

TEST(CornellBox, BudgetsAndCancellationStopWithAPartialResult) {
  const Scene scene = load_scene_file(cornell_box_path());
  const BakeResult capped = bake(scene, parse_settings({"lightmap.resolution=32", "solver.max_iterations=5"}));
  EXPECT_EQ(capped.solution.stop_reason, StopReason::max_iterations);
  EXPECT_EQ(capped.solution.last.iteration, 5);
  EXPECT_GT(capped.solution.last.residual, 1e-3);

  int calls = 0;
  const BakeResult cancelled =
      bake(scene, parse_settings({"lightmap.resolution=32"}), [&](const SolverProgress&) { return ++calls < 3; });
  EXPECT_EQ(cancelled.solution.stop_reason, StopReason::cancelled);
  EXPECT_EQ(cancelled.solution.last.iteration, 3);
  // The residual falls monotonically in a shooting solver: no shot adds more unshot power than it removes.
  for (std::size_t i = 1; i < capped.solution.history.size(); ++i)
    EXPECT_LE(capped.solution.history[i].residual, capped.solution.history[i - 1].residual);
}

}  // namespace
}  // namespace radbake::test
