// What each rule of the effect plan saves (docs/effects.md, docs/performance.md): per rule, its
// scene baked with the plan (auto) and with the effect forced on, alternately, in one run; the
// median times, their ratio, and how far the answers differ. Run by hand on an idle machine:
//   build/release/tests/bench/radbake_effects [--runs 3] [--backend vulkan]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "bake.h"
#include "effect_scenes.h"

namespace radbake::test {
namespace {

struct Rule {
  const char* effect;
  const char* scene;
  SceneBuilder builder;
  std::vector<std::string> forced;  // the setting that makes the bake do the work
  std::vector<std::string> both = {};  // settings of both bakes
};

double seconds_for(const SceneBuilder& builder, const std::vector<std::string>& settings, BakeResult& out) {
  const Scene scene = builder.load();
  const auto t0 = std::chrono::steady_clock::now();
  out = bake(scene, parse_settings(settings));
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

double relative_rms(const BakeResult& a, const BakeResult& b) {
  double sum_sq = 0, sum_ref = 0;
  for (std::size_t i = 0; i < a.solution.irradiance.size(); ++i) {
    const double d = b.solution.irradiance[i] - a.solution.irradiance[i];
    sum_sq += d * d, sum_ref += a.solution.irradiance[i] * a.solution.irradiance[i];
  }
  return sum_ref > 0 ? std::sqrt(sum_sq / sum_ref) : std::sqrt(sum_sq);
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace
}  // namespace radbake::test

int main(int argc, char** argv) {
  using namespace radbake;
  using namespace radbake::test;
  CLI::App app("Time each effect-plan rule against the bake that does the work");
  int runs = 3;
  std::string backend = "vulkan";
  int resolution = 128;
  double texels_per_meter = 24;
  app.add_option("--runs", runs, "Pairs of bakes per rule (median)");
  app.add_option("--backend", backend, "vulkan or reference");
  app.add_option("--resolution", resolution, "Atlas resolution");
  app.add_option("--texels-per-meter", texels_per_meter, "Texel density of the 1 m scenes");
  CLI11_PARSE(app, argc, argv);

  const std::vector<std::string> base = {"solver.backend=" + backend, "lightmap.resolution=" + std::to_string(resolution),
                                         "lightmap.texels_per_meter=" + std::to_string(texels_per_meter), "solver.stop_residual=1e-3",
                                         "solver.patch_size=2"};
  const std::vector<Rule> rules = {
      {"light", "a dark box", dark_box(), {"effects.light=on"}},
      {"visibility", "a lit convex box", lit_box(), {"effects.visibility=on"}},
      {"visibility", "a ground plane, sun and lamp", ground_plane(), {"effects.visibility=on"}},
      {"interreflection", "a black box with a lamp", black_box_with_lamp(), {"effects.interreflection=on"}},
      {"colour", "a grey box with a block", box_with_block(), {"effects.colour=on"}},
      {"receivers", "a lamp room, direct light only", lamp_room(), {"effects.receivers=on"}, {"effects.interreflection=off"}},
      {"receivers", "a ground under a lamp facing up", ground_with_sky_lamp(), {"effects.receivers=on"}},
  };
  std::printf("| effect | scene | texels | with the plan (s) | forced on (s) | forced / plan | irradiance RMS difference |\n");
  std::printf("|---|---|---|---|---|---|---|\n");
  for (const Rule& rule : rules) {
    std::vector<std::string> planned_settings = base;
    planned_settings.insert(planned_settings.end(), rule.both.begin(), rule.both.end());
    std::vector<std::string> forced = planned_settings;
    forced.insert(forced.end(), rule.forced.begin(), rule.forced.end());
    std::vector<double> planned_s, forced_s, ratios;
    BakeResult planned, full;
    seconds_for(rule.builder, planned_settings, planned);  // warm-up: the GPU context, the shaders
    for (int r = 0; r < runs; ++r) {
      planned_s.push_back(seconds_for(rule.builder, planned_settings, planned));
      forced_s.push_back(seconds_for(rule.builder, forced, full));
      ratios.push_back(forced_s.back() / planned_s.back());
    }
    std::printf("| %s | %s | %zu | %.3f | %.3f | %.2f | %.1e |\n", rule.effect, rule.scene, planned.elements.size(), median(planned_s),
                median(forced_s), median(ratios), relative_rms(full, planned));
  }
  return 0;
}
